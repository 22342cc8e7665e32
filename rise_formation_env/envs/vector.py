"""Batched faces of the formation simulator: a vector env, an SB3 ``VecEnv``, a single-agent env.

=======================  ===================================================================
Import                   ``from rise_formation_env import vector``
Batched env              ``vector.make(scenario, num_envs, **overrides)`` ->
                         :class:`FormationVectorEnv`: ``num_envs`` copies of the scenario
                         in one :class:`~rise_formation_env.sim.core.FormationCore` (one fused
                         kernel call per step, no Python loop over environments or robots)
Arrays                   ``(num_envs, n_agents, ...)`` in the order of ``env.agents``
Auto-reset               same step (Gymnasium ``AutoresetMode.SAME_STEP``), see below
SB3                      ``vector.make_sb3_vec_env(scenario, num_envs)``: every (environment,
                         agent) pair is one SB3 environment (parameter sharing)
Single agent             ``rise_formation_env.make_single_agent_env(scenario, agent="F1")``:
                         a Gymnasium env, one follower learns, the others follow the
                         reference policy
=======================  ===================================================================

**Equivalence.** Environment ``k`` of the batch produces exactly (bit for bit,
within a backend) the trajectory of a :func:`~rise_formation_env.parallel_env`
seeded the same way: ``reset(seed=s)`` gives environment ``k`` the seed
``s + k`` (or pass a list of per-environment seeds), and an environment that
auto-resets continues its own key sequence exactly as
``ParallelEnv.reset()`` without a seed does. Observations, rewards and infos
are the ParallelEnv's, as arrays.

**Auto-reset (Gymnasium's same-step convention).** When environment ``k``
terminates or truncates in :meth:`FormationVectorEnv.step`, it is reset in the
same call: the returned ``observations[k]`` is the first observation of its
new episode, ``rewards[k]``, ``terminations[k]``, ``truncations[k]`` are those
of the step that ended the old one, and

* ``infos["final_obs"][k]`` is the terminal observation (``(E, n_agents,
  obs_dim)``, valid where ``infos["_final_obs"]`` is True; also under the
  Gymnasium 0.29 names ``"final_observation"`` / ``"_final_observation"``);
* ``infos["final_info"]`` is the info dict of the ending step (same keys and
  shapes as ``infos``, valid where ``infos["_final_info"]`` is True), while the
  rows of ``infos`` hold the reset infos of the new episode.

These keys are present only on steps where some environment ended.
``metadata["autoreset_mode"]`` says so. ``autoreset_mode="disabled"`` instead
leaves finished environments alone (stepping them is an error) until
``reset(options={"reset_mask": mask})``.

**Infos** are a dict of arrays: per agent ``(E, n_agents)`` (``(E, n_agents,
k)`` for vectors): ``separation_error``, ``bearing_error``, ``ref_error``
(zeros but for the root), ``pose``, ``velocity``, ``tau``, ``clearance``,
``clearance_obstacles``, ``clearance_robots``, ``collision``, ``saturated``,
``reward_formation``, ``reward_effort``, ``reward_collision``; per environment
``(E,)``: ``t``, ``diverged``, ``divergence_cause`` (str), ``divergence_time``
(NaN when not diverged; the ParallelEnv says ``None``). ``infos["robots"]``
holds the core's arrays over *all* robots, ``(E, N, ...)`` (see
:func:`batch_infos`).

Robots that the scenario does not hand out (``controlled:``) are driven by
its reference controller (``config.controller``) in batched form
(``act_batch``) on their own observations; its random draws (the NN input
weights) are seeded, episode by episode, by the environment's episode key, so
they continue the env's seeded stream through unseeded and partial resets.

**Copies and processes.** ``copy.deepcopy`` and ``pickle`` of every face
(this batched env, the SB3 adapter, the single-agent env, the ParallelEnv --
also after it rendered -- and the reference policies) give objects that
continue bit for bit, ``reset()`` included. The SB3 adapter class is
``rise_formation_env.envs.vector.FormationSB3VecEnv`` (built on first use, so that
SB3 stays optional). SB3's ``SubprocVecEnv`` works under the ``fork``,
``forkserver`` and ``spawn`` start methods (numba's fork-safe threading layer:
:mod:`rise_formation_env.sim.backends`).
"""

from __future__ import annotations

from .infos import AGENT_INFO_KEYS, ENV_INFO_KEYS
from .sb3_vec_env import make_sb3_vec_env
from .single_agent import SingleAgentFormationEnv, make_single_agent_env
from .vector_env import FormationVectorEnv, batch_infos, make, validate_batch_actions  # noqa: F401

__all__ = [
    "FormationVectorEnv",
    "make",
    "batch_infos",
    "make_sb3_vec_env",
    "make_single_agent_env",
    "SingleAgentFormationEnv",
    "AGENT_INFO_KEYS",
    "ENV_INFO_KEYS",
]


def __getattr__(name: str):
    if name == "FormationSB3VecEnv":  # built lazily: importing vector does not import SB3
        from . import sb3_vec_env

        return sb3_vec_env.FormationSB3VecEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
