"""studio.paths: the shipped data of a checkout or a wheel, the user data directory, user first."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path
from types import ModuleType

import pytest

from studio import paths
from studio.cli import main
from studio.sim.scene import load_named, shipped_scenes

CHECKOUT = Path(__file__).resolve().parents[2]


def test_a_checkout_reads_its_top_level_folders() -> None:
    """Run from the source tree (an editable install), edits to scenes/ and recordings/ count."""
    assert paths.checkout_root() == CHECKOUT
    assert paths.scenes_dir() == CHECKOUT / "scenes"
    assert paths.recordings_dir() == CHECKOUT / "recordings"


def _installed_copy(site: Path) -> ModuleType:
    """studio/paths.py as a wheel lays it out: site/studio/paths.py beside site/studio/data/."""
    package = site / "studio"
    (package / "data" / "scenes").mkdir(parents=True)
    (package / "data" / "recordings").mkdir()
    shutil.copyfile(CHECKOUT / "studio" / "paths.py", package / "paths.py")
    spec = importlib.util.spec_from_file_location("installed_paths", package / "paths.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_an_installed_package_reads_its_data_folder(tmp_path: Path) -> None:
    """Away from a checkout, the shipped data is the package's studio/data copy."""
    installed = _installed_copy(tmp_path / "site-packages")
    data = tmp_path / "site-packages" / "studio" / "data"
    (data / "scenes" / "tabletop.json").write_text("{}")
    assert installed.checkout_root() is None
    assert installed.scenes_dir() == data / "scenes"
    assert installed.recordings_dir() == data / "recordings"
    assert installed.find("scenes", "tabletop.json") == data / "scenes" / "tabletop.json"


def test_the_user_dir_is_omniguide_home_else_dot_omniguide(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(paths.HOME_ENV, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert paths.user_dir() == tmp_path / ".omniguide"
    assert paths.session_file() == tmp_path / ".omniguide" / "studio_session.json"
    monkeypatch.setenv(paths.HOME_ENV, str(tmp_path / "elsewhere"))
    assert paths.user_dir() == tmp_path / "elsewhere"
    assert paths.results_dir("semantic") == tmp_path / "elsewhere" / "results" / "semantic"
    assert paths.user_folder("recordings") == tmp_path / "elsewhere" / "recordings"
    assert not (tmp_path / "elsewhere").exists()  # looked up, never created by a lookup


def test_reading_looks_in_the_user_dir_first(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A user's file shadows the shipped one of that name; names list both folders once."""
    monkeypatch.setenv(paths.HOME_ENV, str(tmp_path))
    shipped = paths.recordings_dir() / "drawer_top.json"
    assert paths.find("recordings", "drawer_top.json") == shipped
    mine = tmp_path / "recordings" / "drawer_top.json"
    mine.parent.mkdir()
    mine.write_text("{}")
    (tmp_path / "recordings" / "wave.json").write_text("{}")
    assert paths.find("recordings", "drawer_top.json") == mine
    assert paths.find("recordings", "nothing.json") is None
    assert paths.names("recordings") == ["drawer_bottom", "drawer_top", "wave"]


def test_a_user_scene_is_offered_and_loaded_but_a_saved_config_is_no_scene(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(paths.HOME_ENV, str(tmp_path))
    folder = tmp_path / "scenes"
    folder.mkdir()
    doc = (paths.scenes_dir() / "tabletop.json").read_text().replace('"tabletop"', '"my_table"', 1)
    (folder / "my_table.json").write_text(doc)
    (folder / "tabletop.guidance.json").write_text("{}")
    assert "my_table" in shipped_scenes() and "tabletop.guidance" not in shipped_scenes()
    assert load_named("my_table").source == str(folder / "my_table.json")
    assert load_named("tabletop").source == str(paths.scenes_dir() / "tabletop.json")


def test_data_dir_flag_sets_the_user_dir_for_the_command_and_its_workers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(paths.HOME_ENV, raising=False)
    # --trials 0 is refused after the flag is applied and before any work
    assert (
        main(["--data-dir", str(tmp_path), "eval", "--task", "single_pick", "--trials", "0"]) == 1
    )
    assert paths.user_dir() == tmp_path.resolve()
