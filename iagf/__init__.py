"""IAGF-SA core: the paper's math, the simulated Panda, policies and simulated operators.

Pure library code — no I/O, sockets, threads or clocks (see README, "Architecture").
Equations follow "Shared Autonomy Assisted by Impedance-Driven Anisotropic Guidance Field"
(RA-L 2026); each module's docstring names the equation it implements.
"""

__version__ = "0.1.0"
