"""Where the FMUs come from: the search order, and when a folder is built into or refused."""

import os
from pathlib import Path

import pytest

from cosim.apps import fmus as fmus_mod
from cosim.apps.fmus import ensure_fmus
from cosim.apps.paths import UsageError
from cosim.run.scenarios import PROJECT_FMUS, find_fmus, fmus_missing


def _complete(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for identifier in PROJECT_FMUS:
        (folder / f"{identifier}.fmu").write_bytes(b"stand-in")
    return folder


@pytest.fixture
def here(tmp_path, monkeypatch):
    """An empty current folder, no $AVIS_FMUS, and a build that is recorded, not run."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("AVIS_FMUS", raising=False)
    built = []

    def fake_build(out, gains=None, gateway=True, only_missing=False, say=None):
        built.append(Path(out))
        return [_complete(Path(out)) / f"{i}.fmu" for i in PROJECT_FMUS]

    monkeypatch.setattr(fmus_mod, "build_fmus", fake_build)
    return tmp_path, built


def test_search_order(here, monkeypatch):
    tmp, built = here
    said = []
    # nothing anywhere: built into ./build/fmus, said first
    assert ensure_fmus(say=said.append) == Path("build/fmus")
    assert built == [Path("build/fmus")] and said[0].startswith("no FMUs in build/fmus (nor in "
                                                                "demo-output/fmus): building")
    # the demo's folder is used when build/fmus is not complete
    (tmp / "build" / "fmus" / "ItsController.fmu").unlink()
    _complete(tmp / "demo-output" / "fmus")
    assert find_fmus() == Path("demo-output/fmus") and ensure_fmus() == Path("demo-output/fmus")
    # a complete build/fmus comes first
    _complete(tmp / "build" / "fmus")
    assert ensure_fmus() == Path("build/fmus")
    # $AVIS_FMUS, then a named folder, before both
    other = _complete(tmp / "other")
    monkeypatch.setenv("AVIS_FMUS", str(other))
    assert ensure_fmus() == other
    assert ensure_fmus(tmp / "demo-output" / "fmus") == tmp / "demo-output" / "fmus"
    assert len(built) == 1


def test_a_named_folder_is_built_into_unless_it_holds_other_fmus(here):
    tmp, built = here
    assert ensure_fmus(tmp / "new", say=lambda s: None) == tmp / "new"
    assert built == [tmp / "new"]
    mine = tmp / "mine"
    mine.mkdir()
    (mine / "MyController.fmu").write_bytes(b"x")
    with pytest.raises(UsageError, match=r"--fmus '.*mine' holds MyController.fmu but not the "
                                         r"project's AvisPlant.fmu, .*; --fmus names the folder"):
        ensure_fmus(mine)
    # the default folder, when it is where the user's controller lives, is not built into
    own = tmp / "build" / "fmus"
    own.mkdir(parents=True)
    (own / "MyController.fmu").write_bytes(b"x")
    with pytest.raises(UsageError, match=r"is the folder of the controller MyController.fmu"):
        ensure_fmus(None, controller_fmu=own / "MyController.fmu")
    assert built == [tmp / "new"]            # neither was built into


def test_a_folder_that_cannot_be_written_is_refused(here, tmp_path):
    ro = Path("/sys") if os.geteuid() == 0 else tmp_path / "ro"
    if ro != Path("/sys"):
        ro.mkdir()
        ro.chmod(0o555)
    with pytest.raises(UsageError, match=r"lacks AvisPlant.fmu, .* and cannot be written to "
                                         r"build them \(permission denied\)"):
        ensure_fmus(ro)


def test_fmus_missing_names_the_files(tmp_path):
    (tmp_path / "AvisPlant.fmu").write_bytes(b"x")
    assert fmus_missing(tmp_path, ("AvisPlant", "GroundVibration")) == ["GroundVibration.fmu"]
    assert fmus_missing(tmp_path / "nowhere")[0] == "AvisPlant.fmu"
