"""The device client: the link (commands with counters and CRCs, acknowledgements,
retries, sequence upload, heartbeat; ``link``) and the observer of what the device
reports (device clock, state timeline, faults; ``observer``).

May import ``canbus``, ``contract`` and the base modules; never traffic analysis,
navigation or anything above.
"""
