"""The monitor page: its server (``server``, standard library only), the state it reads from
a campaign folder (``state``), the page (``page``) and its hand-drawn plots (``drawing``)."""
