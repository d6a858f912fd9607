"""Buses and logs: opening any python-can bus from command-line flags (``buses``) and
reading and writing every python-can log format, crash-safe (``logs``).

Knows frames, not messages: it may import the base modules and ``contract``, never the
device client, decoding or anything above.
"""
