"""Buses and logs: opening any python-can bus from command-line flags (``buses``),
writing every python-can log format crash-safe (``logs``), and reading logs as blocks of
frames in numpy arrays (``frames``, ``blocks``: the vectorised readers ``blf_blocks`` and
``candump_blocks``, python-can's reader for the other formats; ``follow`` for a log
still being written; ``formats``: the suffixes; ``imports``: python-can without mf4).

Knows frames, not messages: it may import the base modules and ``contract``, never the
device client, decoding or anything above.
"""
