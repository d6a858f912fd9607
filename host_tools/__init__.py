"""Bench host tools for a RINS gimbal controller (``rins-host``): drive, record, decode,
inspect, analyse rotation sequences, navigate.

Relies on nothing of the device but the DBC in ``dbc/``; ``firmware_sim`` is started
only by the orchestration seam ``host_tools.emulation.seam``.

The folders are the layers; imports point down only (``tests/test_architecture.py``
enforces it, cycles included)::

    base        exceptions, earth, durations, error_config, arguments, outputs, stop_signals
                (import nothing of ours above)
    contract    the DBC, the E2E rule, signal layouts
    canbus      buses and logs
    device      the device client: link, observer, session
    traffic     decode, inspect, busload
    nav         decoded input, error dynamics, models, report
    sequences   sequence text, per-motion errors, conditions, designer
    emulation   the seam to firmware_sim, emulated cases
    plots       figures
    commands    one module per subcommand
    cli         dispatch
"""
