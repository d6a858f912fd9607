"""Emulation: the one seam that starts ``firmware_sim`` (``seam``) and the emulated
cases of ``demo`` and ``compare`` (``cases``).

The only host package that may import ``firmware_sim``; it may import every host layer
below it (device, traffic, nav, sequences).
"""
