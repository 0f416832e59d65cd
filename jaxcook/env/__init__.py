"""The Overcooked simulator: layouts, state, dynamics, observations, interop and rendering."""

from jaxcook.env.batched import BatchedOvercooked, to_batch_major, to_batch_minor
from jaxcook.env.dynamics import empty_state, reset_state, transition
from jaxcook.env.env import OBSERVATIONS, AutoResetInfo, Overcooked, check_actions, make_batched_params, make_params
from jaxcook.env.interop import StateDictError, parse_state_string, state_from_dict, state_to_dict
from jaxcook.env.layouts import (
    CLASSIC_LAYOUTS,
    LAYOUT_ALIASES,
    Layout,
    LayoutError,
    LayoutSpec,
    Tile,
    build_layout,
    canonical_name,
    layout_spec,
    stack_layouts,
)
from jaxcook.env.spec import EnvSpec, EnvSpecError
from jaxcook.env.types import (
    EVENT_TYPES,
    NUM_ACTIONS,
    NUM_EVENTS,
    Action,
    EnvParams,
    Event,
    Obj,
    Rules,
    State,
    StepInfo,
)

__all__ = [name for name in dir() if not name.startswith("_")]
