"""Studies before anything moves: the fast simulated path (``fast_study``) and the trade-off
between planned hours and error (``tradeoff``, its metrics and what it writes)."""
