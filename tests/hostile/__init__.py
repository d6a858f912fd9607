"""The hostile suite: damaged logs, foreign files and nonsense values against the promise
(one line on stderr, exit 0/1/2, never a traceback, no earlier output changed)."""
