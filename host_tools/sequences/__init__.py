"""Rotation-sequence analysis: the 16 motions and sequence text (``motions``), each
motion's attitude error per error term, closed form and quadrature (``motion_errors``),
the optimal conditions (``conditions``) and the exhaustive designer (``design``).

Pure analysis of the paper's equations: may import ``nav``'s error dynamics, the base
modules, numpy and scipy; never a bus, a log or the device.
"""
