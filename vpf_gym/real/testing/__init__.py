"""Test rigs for the real-robot stack: simulated devices and the fault-injection suite.

Nothing here runs on a robot. The device simulators speak the real protocols over a
pseudo-terminal or a TCP socket, so the links, :class:`~vpf_gym.real.RealRobotEnv` and
the tests exercise the same code as on hardware, and drive the simulator's pymunk robot
(:class:`~vpf_gym.real.sim_robot.SimDrive`, the same drive as ``link="sim"``):

* :mod:`~vpf_gym.real.testing.devices` -- :class:`SimDevice`, what every device shares
  (thread, clocked physics, :class:`Faults`, stop bookkeeping);
* :mod:`~vpf_gym.real.testing.transports` -- the pty and socket endpoints;
* :mod:`~vpf_gym.real.testing.ev3_brick` -- :class:`SimEV3Brick`, LEGO direct commands;
* :mod:`~vpf_gym.real.testing.bridge_firmware` -- :class:`SimBridgeFirmware` on
  :mod:`~vpf_gym.real.testing.bridge_core` (the C firmware's state machine in Python);
* :mod:`~vpf_gym.real.testing.fault_suite` -- RealRobotEnv against every injected fault
  (``python -m vpf_gym.real.testing.fault_suite``; imported on its own, it needs the env).
"""

from __future__ import annotations

from vpf_gym.real.testing.bridge_firmware import SimBridgeFirmware
from vpf_gym.real.testing.devices import STANDSTILL, Faults, SimDevice, StopEvent
from vpf_gym.real.testing.ev3_brick import SimEV3Brick

__all__ = ["STANDSTILL", "Faults", "SimBridgeFirmware", "SimDevice", "SimEV3Brick", "StopEvent"]
