"""The experiments: the paper's setup and its computer, the paper and latency
experiments, evaluations and sweeps of cells (locally or on Ray), and their figures.

* :mod:`~vpf_gym.experiments.paper_setup`, :mod:`~vpf_gym.experiments.platform`: the
  paper's experiment set-up and the compute model of its PC;
* :mod:`~vpf_gym.experiments.evaluation`: one episode on a modelled computer;
* :mod:`~vpf_gym.experiments.runs`: one evaluation cell and ``vpf-gym evaluate``;
* :mod:`~vpf_gym.experiments.paper`, :mod:`~vpf_gym.experiments.latency`: the
  benchmarks ``vpf-gym bench paper|latency``;
* :mod:`~vpf_gym.experiments.sweep`: grids of cells, resumable, on Ray or a pool;
* :mod:`~vpf_gym.experiments.plotting`: figures and tables.
"""
