"""What makes a checkpoint file this project's, without torch: the format's constants and predicates on the loaded
object, shared by models/checkpoint.py (which writes and loads them) and io/outputs.py (which may replace them)."""

from __future__ import annotations

from typing import Any

CHECKPOINT_FORMAT = 1
#: The paper's layout: every state_dict key under a LightningModule holding a wrapper holding the network.
REFERENCE_PREFIX = "_model._model."


def is_reference_checkpoint(obj: Any) -> bool:
    """The paper's layout: a Lightning-style dict whose state_dict keys all start with "_model._model."."""
    state = obj.get("state_dict") if isinstance(obj, dict) else None
    return (isinstance(state, dict) and bool(state) and "format" not in obj
            and all(isinstance(k, str) and k.startswith(REFERENCE_PREFIX) for k in state))


def written_here(obj: Any) -> bool:
    """A loaded checkpoint that this project wrote: ours, or the reference layout as --save-format reference writes
    it (our meta under "uda_ros")."""
    if not isinstance(obj, dict) or not isinstance(obj.get("state_dict"), dict):
        return False
    return obj.get("format") == CHECKPOINT_FORMAT or (is_reference_checkpoint(obj) and isinstance(obj.get("uda_ros"), dict))
