"""The Overcooked engine: layouts as data, a batched numpy transition, encodings and rendering."""
from .constants import Action, Direction, Obj, Terrain
from .engine import StepResult, step
from .layouts import Layout, available_layouts, load_layout
from .lossless import encode_lossless
from .state import EngineState
from .state_dict import StateDictError, from_state_dict, to_state_dict

__all__ = [
    "Action", "Direction", "Obj", "Terrain", "StepResult", "step", "Layout", "available_layouts",
    "load_layout", "encode_lossless", "EngineState", "StateDictError", "from_state_dict", "to_state_dict",
]
