"""Scan modes: how the arms measure. Stop-and-go moves, settles and reads at every
configuration; a fly scan (``fly``) moves along paths while the detector streams."""
