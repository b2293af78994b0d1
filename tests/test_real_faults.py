"""Every injected fault against RealRobotEnv on both simulated devices.

Each case runs one short episode (``vpf_gym.real.testing.fault_suite.run_fault``): the env must
never block a step beyond its timeouts (the time the operating system kept the thread
waiting to run aside), raise nothing, report the fault in ``info``, and
after the host stops commanding (silence, unplug, a hung agent) the simulated motors
must be commanded to zero within the lease and be at rest within 0.5 s.
"""

from __future__ import annotations

import pytest

from vpf_gym.real.testing import Faults, SimBridgeFirmware, SimEV3Brick
from vpf_gym.real.testing.fault_suite import BACKENDS, FAULTS, STANDSTILL_LIMIT, run_fault


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("fault", FAULTS)
def test_fault_is_survived(fault: str, backend: str) -> None:
    transport = "socket" if fault == "replug" else "pty"
    r = run_fault(fault, backend, transport)
    assert not r.error, r.error
    # the env's part of its longest step (less the OS's run-queue wait: the load's)
    assert r.max_env_time <= r.step_bound, (r.max_env_time, r.max_os_wait, r.step_bound)
    assert r.max_env_time <= r.max_step_time
    assert r.reported, r
    if fault != "none":
        assert r.injected >= 1
    if fault in ("silence", "unplug", "host_silent"):
        lease = 0.1 + 0.1  # dt + 0.1, the env's default lease
        assert r.stop_latency <= lease + 0.05  # one firmware tick and scheduling slack
        assert r.standstill_latency <= STANDSTILL_LIMIT
    assert r.rest_after_close <= STANDSTILL_LIMIT, r  # acknowledged STOP, else the lease
    if fault == "unplug":
        assert r.truncated_by == "link"
    elif fault == "camera":
        assert r.truncated_by == "camera"
    elif fault == "crc" and backend == "ev3":
        # a corrupted length prefix desynchronises the brick (the EV3 protocol has no
        # delimiter nor checksum): then the link timeout ends the episode
        assert r.truncated_by in ("", "link"), r.truncated_by
    else:
        assert r.truncated_by == "", r.truncated_by  # the episode went on
    assert r.survived


@pytest.mark.parametrize("backend", BACKENDS)
def test_crc_fault_corrupts_the_bytes_to_the_device_too(backend: str) -> None:
    # device-bound corruption on both backends: the EV3 protocol has no CRC, so the
    # brick must survive (and answer) corrupted commands -- test_fault_is_survived runs
    # it end to end; this checks the injection itself, independent of the random draws
    from vpf_gym.real.testing.fault_suite import FaultResult, _inject

    faults = Faults()
    cls = SimBridgeFirmware if backend == "bridge" else SimEV3Brick
    with cls(faults=faults) as device:
        _inject("crc", device, None, faults, FaultResult("crc", backend, "pty"))  # type: ignore[arg-type]
    assert faults.corrupt_prob > 0.0 and faults.corrupt_input_prob > 0.0
