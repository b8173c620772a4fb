"""The policy line at the top of the side bar: which policy runs (a dropdown of the shipped
checkpoints and the one the studio was started with) and the mode the preview plans in.

The panel owns the handles and the choices (label -> checkpoint file); loading a policy and its
config is the studio's (on its worker), reached through `choose`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import viser

from studio.app.hooks import Notify
from studio.app.inputs import guarded
from studio.app.lookahead_view import mode_label
from studio.policies.checkpoint import BUNDLED
from studio.policies.modes import Mode

CHECKPOINTS = BUNDLED.parent


def shipped_checkpoints() -> list[Path]:
    """The checkpoints that ship in the package, the bundled one first, then by name."""
    others = sorted(p for p in CHECKPOINTS.glob("*.pt") if p.name != BUNDLED.name)
    return [BUNDLED, *others]


def checkpoint_label(path: Path) -> str:
    """What the dropdown calls a checkpoint file (as studio.app.command.policy_label does)."""
    return f"{path.name} (bundled)" if path.resolve() == BUNDLED.resolve() else path.name


def session_key(path: Path | None) -> str | None:
    """How the session file names a checkpoint: a shipped one by its file name, another by its
    path; None for a policy that is no file (a factory's)."""
    if path is None:
        return None
    if path.resolve().parent == CHECKPOINTS.resolve():
        return path.name
    return str(path)


def checkpoint_of(key: str) -> Path:
    """The checkpoint file a session's `policy` names (see session_key)."""
    shipped = CHECKPOINTS / key
    return shipped if Path(key).name == key and shipped.is_file() else Path(key)


def describe_mode(mode: Mode | None, conditioned: bool) -> str:
    """The mode line: the slot and face a mode-conditioned policy plans in."""
    if not conditioned:
        return "Mode: none (the policy takes no mode)"
    if mode is None:
        return "Mode: not chosen yet"
    return f"Mode: **{mode_label(mode)}**"


class PolicyPanel:
    def __init__(
        self,
        gui: viser.GuiApi,
        launched: tuple[str, Path | None],
        notify: Notify,
        choose: Callable[[str], None],
    ) -> None:
        """`launched`: the label and file (None: no file) of the policy the studio started with;
        `choose(label)`: loads the policy of that label."""
        name, file = launched
        self.choices: dict[str, Path | None] = {
            checkpoint_label(p): p for p in shipped_checkpoints()
        }
        shipped = self.label_of(file) if file is not None else None
        if shipped is None:
            self.choices[name] = file
        else:
            name = shipped  # a shipped checkpoint, under the dropdown's name for it
        self.launched = name
        self.text = gui.add_markdown(f"Policy: **{name}**")
        self.dropdown = gui.add_dropdown("Policy", tuple(self.choices), initial_value=name)
        self.mode_text = gui.add_markdown(describe_mode(None, False))
        self.dropdown.on_update(
            guarded(notify, "Policy", lambda _: choose(str(self.dropdown.value)))
        )

    def label_of(self, file: Path) -> str | None:
        """The choice that loads `file`, if one does."""
        for label, path in self.choices.items():
            if path is not None and path.resolve() == file.resolve():
                return label
        return None

    def show(self, name: str) -> None:
        """`name` runs: the line and the dropdown say so (setting the dropdown to the policy
        that runs already loads nothing)."""
        self.text.content = f"Policy: **{name}**"
        if name in self.choices and self.dropdown.value != name:
            self.dropdown.value = name

    def show_mode(self, mode: Mode | None, conditioned: bool) -> None:
        self.mode_text.content = describe_mode(mode, conditioned)
