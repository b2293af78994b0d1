"""FC distilled into a small MLP: the policy (NumPy), the agent, and its training (torch).

* :mod:`~vpf_gym.agents.distilled.policy`: :class:`MLPPolicy` and its ``.npz`` weights file;
* :mod:`~vpf_gym.agents.distilled.agent`: :class:`DistilledFC`, the frame agent ``distilled_fc``;
* :mod:`~vpf_gym.agents.distilled.training`: the torch twin of the policy and its fit (imported
  only when training; ``benchmarks/distill_fc.py`` runs behaviour cloning and DAgger).
"""

from vpf_gym.agents.distilled.agent import DistilledFC
from vpf_gym.agents.distilled.policy import DEFAULT_WEIGHTS, INPUTS, MLPPolicy, WeightsError

__all__ = ["DEFAULT_WEIGHTS", "INPUTS", "DistilledFC", "MLPPolicy", "WeightsError"]
