"""Running a campaign: the reference cadence (``schedule``), the bench's devices (``bench``,
``bench_status``, ``safe_state``), white-reference strategies (``white``), the runner and its
journal (``runner``, ``journal``), and the campaign folder (``folder``, ``folder_lock``)."""
