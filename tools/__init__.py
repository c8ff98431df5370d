"""Tools for the tests and the benchmarks, kept out of the installed packages.

pyproject.toml installs guidance, fdm, comms, aircraft and shoal; this directory is not among
them, so a wheel does not ship it (tests/test_layers.py holds both: no installed package
imports it, and the package list names it nowhere). The tests find it through pytest's
``pythonpath = ["."]`` (pyproject.toml), the benchmarks by putting the repository root on
``sys.path``; a tool run as a program is ``python -m tools.NAME`` from the repository root.

* :mod:`tools.netem`: real packet loss (nftables) and delay (a UDP relay) on the wire;
* :mod:`tools.jsbsim_bench`: JSBSim throughput floors and a fixed-setpoint autopilot.
"""
