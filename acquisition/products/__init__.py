"""Products of a campaign folder: ``process`` (samples to matrices, textures, fits, MERL and
the renderer export), each product judged as its reader reads it (``judgement``), built
beside ``products/`` and swapped in whole (``staging``), the CSV export (``export``), the
Markdown report (``report``), per-capture work on a cluster (``executors``)."""
