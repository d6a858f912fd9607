"""The device client: the link (commands with counters and CRCs, acknowledgements,
retries, sequence upload, heartbeat; ``link``), the observer of what the device
reports (device clock, state timeline, faults; ``observer``; one per link), and the
session that drives a device through a run the way a bench engineer does (prepare,
upload, start, watch, stop; ``session``, used by ``run``, ``demo`` and ``compare``).

May import ``canbus``, ``contract`` and the base modules; never traffic analysis,
navigation or anything above.
"""
