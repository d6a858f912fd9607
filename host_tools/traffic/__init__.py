"""Traffic: decoding logs into unit-scaled arrays with the IMU stream reassembled
(``decode``), traffic figures and the device timeline of a log or live bus (``inspect``)
and the DBC's bus-load budget (``busload``).

May import ``device`` (the observer), ``canbus``, ``contract`` and the base modules.
"""
