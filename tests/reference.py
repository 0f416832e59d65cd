"""Helpers to drive the reference engine (``overcooked==0.2.1``) beside jaxcook in differential tests."""

from __future__ import annotations

import numpy as np

from jaxcook.env.interop import state_arrays_from_dict

REFERENCE_NAMES = {
    "cramped_room": "cramped_room",
    "asymmetric_advantages": "asymmetric_advantages",
    "coordination_ring": "coordination_ring",
    "forced_coordination": "forced_coordination",
    "counter_circuit": "counter_circuit_o_1order",
}


def reference_mdp(layout: str, rules: str):
    from overcooked.mdp.overcooked_mdp import OvercookedGridworld

    return OvercookedGridworld.from_layout_name(REFERENCE_NAMES[layout], old_dynamics=(rules == "2019"))


def reference_actions():
    from overcooked.mdp.actions import Action

    return Action.INDEX_TO_ACTION


def rollout_reference(mdp, actions: np.ndarray, terrain: np.ndarray, start_state=None, with_obs=False):
    """Step the reference through ``actions`` [T, 2]; return per-step arrays of states, rewards and events.

    States are converted to jaxcook's numpy fields (from the reference's own ``to_dict``), recorded *after*
    each step. Events are [T, 2, 25] bool in the reference's EVENT_TYPES order.
    """
    from overcooked.mdp.overcooked_mdp import EVENT_TYPES

    index_to_action = reference_actions()
    state = mdp.get_standard_start_state() if start_state is None else start_state
    out_states, sparse, shaped, events, obs = [], [], [], [], []
    for t in range(len(actions)):
        joint = tuple(index_to_action[int(a)] for a in actions[t])
        state, infos = mdp.get_state_transition(state, joint)
        out_states.append(state_arrays_from_dict(state.to_dict(), terrain))
        sparse.append(infos["sparse_reward_by_agent"])
        shaped.append(infos["shaped_reward_by_agent"])
        events.append([[infos["event_infos"][e][i] for e in EVENT_TYPES] for i in range(2)])
        if with_obs:
            obs.append(np.stack(mdp.lossless_state_encoding(state)))
    stacked = {k: np.stack([s[k] for s in out_states]) for k in out_states[0]}
    result = dict(
        states=stacked,
        sparse=np.asarray(sparse, np.float32),
        shaped=np.asarray(shaped, np.float32),
        events=np.asarray(events, bool),
    )
    if with_obs:
        result["obs"] = np.stack(obs)
    return result
