"""TAQS toolkit: the shared kernel and the command line.

The pipeline lives in the top-level packages, each one concept:

- ``flightlog``  -- reading and writing flight logs (MCAP, TAQS profile; ULog import). The only
  package besides ``taqs.cli`` that opens files.
- ``estimation`` -- EKF and RTS smoother over a flight's sensor arrays.
- ``sysid``      -- time-domain identification of a_i1, b_i and the actuator dynamics.
- ``controller`` -- the paper's robust tracking controller, mixer, analysis.
- ``sim``        -- the TAQS plant, sensors and the paper's flights (truth for tests).
- ``replay``     -- the controller flown on an identified model against a recorded flight.
- ``taqs.cli``   -- the ``taqs`` command: parse, call, print, exit code.

``taqs.errors`` holds the project's exception hierarchy (one base, each subclass also a
built-in), shared by every package.
"""

__version__ = "0.1.0"
__all__ = ["__version__"]
