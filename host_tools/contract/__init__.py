"""The contract, host side: the DBC (``dbc``), its E2E rule of rolling counters and CRCs
(``e2e``; ``CounterCheck`` is the host's one counter-continuity rule, for ``decode`` and
``inspect``) and the signal layouts the batch decoder reads (``layouts``).

Owns everything the host knows of the device, which is the DBC alone. May import only
the base modules (``host_tools.exceptions``) and libraries (cantools, crccheck, numpy).
"""
