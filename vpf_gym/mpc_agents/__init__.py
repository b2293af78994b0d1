"""The paper's NMPC agents: error model, NC/SC/FC controllers, SB3-style agents.

* :mod:`~vpf_gym.mpc_agents.model`: the error model (eqs 9-15, 30, 40-42).
* :mod:`~vpf_gym.mpc_agents.nmpc_config`: ``NMPCConfig``, a controller's settings.
* :mod:`~vpf_gym.mpc_agents.transcription`: the NMPC problem as a CasADi NLP.
* :mod:`~vpf_gym.mpc_agents.backend`: the solver and the step function it compiles.
* :mod:`~vpf_gym.mpc_agents.codegen`: C code generation and the compiled-library cache.
* :mod:`~vpf_gym.mpc_agents.reporting`: ``SolveReport``, counters, failure fallback.
* :mod:`~vpf_gym.mpc_agents.nmpc`: the controllers (Algorithm 1, SC's branches).
* :mod:`~vpf_gym.mpc_agents.agent`: ``NominalNMPC``, ``StableNMPC``, ``FeasibleNMPC``.
"""

from vpf_gym.mpc_agents.agent import FeasibleNMPC, NMPCAgent, NominalNMPC, StableNMPC
from vpf_gym.mpc_agents.model import ErrorModel
from vpf_gym.mpc_agents.nmpc import NMPCController, make_controller
from vpf_gym.mpc_agents.nmpc_config import NMPCConfig
from vpf_gym.mpc_agents.reporting import SolveReport

__all__ = [
    "ErrorModel",
    "FeasibleNMPC",
    "NMPCAgent",
    "NMPCConfig",
    "NMPCController",
    "NominalNMPC",
    "SolveReport",
    "StableNMPC",
    "make_controller",
]
