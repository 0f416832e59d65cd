"""jaxcook from where researchers already work: faces of the simulator for other projects' APIs, each in its own
module so that importing one needs only its own project (all optional extras):

* :mod:`jaxcook.compat.jaxmarl_env`: JaxMARL's ``MultiAgentEnv`` interface, jax-native (no jaxmarl import).
* :mod:`jaxcook.compat.pettingzoo_env`: a PettingZoo ``ParallelEnv`` (``pip install jaxcook[pettingzoo]``).
* :mod:`jaxcook.compat.gymnasium_env`: a Gymnasium ``Env`` (one game, joint action) and a ``VectorEnv`` on the
  batched engine (``pip install jaxcook[gymnasium]``).
* :mod:`jaxcook.compat.overcooked_ai_agent`: a jaxcook policy as an overcooked_ai ``Agent``.

:mod:`jaxcook.compat.core` holds what the numpy faces share (the jitted game, action checks, spaces' bounds).
"""
