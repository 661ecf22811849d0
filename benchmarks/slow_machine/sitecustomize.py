"""A machine ``FPCTL_SLOW_CLOCK`` times slower, simulated in every Python process that starts with this folder on
``PYTHONPATH`` (worker processes included): each clock of :mod:`time` runs that many times fast
(:func:`fpctl.cpu.slow_clocks`). Without the variable it does nothing.

Usage::

    PYTHONPATH=benchmarks/slow_machine FPCTL_SLOW_CLOCK=10 fpctl compare --controllers mpc

By default fpctl's results read no clock, so they are the same to the bit; only the reported times (solve time
per step) grow tenfold. The MPC's real-time mode (``realtime = true``) does read one.
"""

import os

_factor = os.environ.get("FPCTL_SLOW_CLOCK")
if _factor:
    from fpctl.cpu import slow_clocks

    _SLOW = slow_clocks(float(_factor))  # kept: a collected context would restore the clocks
    _SLOW.__enter__()  # for the whole life of the process
