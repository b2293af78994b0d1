"""``distilled_fc``: the paper's FC NMPC distilled into a small MLP, one compiled call.

:class:`DistilledFC` is a :class:`vpf_gym.agents.FrameAgent` like FC itself: it reads
the frame with the same :class:`~vpf_gym.agents.FeatureReader` (the vision module for
images, or a ``features`` vector), holds its last command when the path is not visible,
saturates to ``omega_max`` and maps omega to the env's action. Only :meth:`decide`
differs: instead of an SQP solve it evaluates one
:class:`~vpf_gym.agents.distilled.policy.MLPPolicy`, a few small matrix products and ``tanh``
in one compiled loop (torch is needed to train it, not to run it).

The policy's inputs are named in its weights file, each something the agent sees:

* ``Z`` [m], ``theta_r`` [rad], ``curvature`` [1/m]: the frame's features, the ones FC
  uses (FC holds c constant over its horizon, as the paper does);
* ``speed`` [m/s]: the agent's forward speed v, a fixed setting of the task (FC's
  model uses it too);
* ``prev_omega`` [rad/s]: the agent's own previous command (FC's warm start carries
  its previous plan from frame to frame).

Weights: ``vpf_gym/data/distilled_fc.npz``, package data that installs with the
package (written by ``benchmarks/distill_fc.py``; its JSON sidecar
``vpf_gym/data/distilled_fc.json`` says how it
was trained).

To the platform model (:func:`vpf_gym.experiments.platform.agent_work`) a decision is one policy
evaluation (``Work(evaluations=1)``): the agent has no solver report.
"""

from __future__ import annotations

from vpf_gym.agents import FrameAgent, Observation
from vpf_gym.agents.distilled.policy import DEFAULT_WEIGHTS, INPUTS, MLPPolicy
from vpf_gym.envs.task import TaskSpec


class DistilledFC(FrameAgent):
    """FC's decisions from one :class:`MLPPolicy` evaluation per visible frame.

    The arguments of :class:`vpf_gym.agents.FrameAgent`, plus ``weights``: a path to
    an ``.npz`` file (default :data:`DEFAULT_WEIGHTS`) or an :class:`MLPPolicy`.
    """

    def __init__(
        self,
        spec: TaskSpec,
        source: str = "auto",
        vision_method: str = "lsq",
        weights: str | MLPPolicy = DEFAULT_WEIGHTS,
    ) -> None:
        super().__init__(spec, source, vision_method)
        self.policy = weights if isinstance(weights, MLPPolicy) else MLPPolicy.load(weights)
        self._pick = tuple(INPUTS.index(n) for n in self.policy.inputs)
        self._frame_and_speed = self.policy.inputs == ("Z", "theta_r", "curvature", "speed")

    def features(self, o: Observation) -> list[float]:
        """The policy's raw inputs for a frame (in the order of ``policy.inputs``)."""
        every = (o.Z, o.theta_r, o.curvature, self.speed, self._last_omega)  # = INPUTS
        return [every[i] for i in self._pick]

    def decide(self, o: Observation) -> float:
        """One MLP evaluation: omega [rad/s] (saturated afterwards by eq 41)."""
        if self._frame_and_speed:  # the committed policy's inputs, without the indexing
            return self.policy((o.Z, o.theta_r, o.curvature, self.speed))
        return self.policy(self.features(o))
