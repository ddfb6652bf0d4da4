"""``extends``: a profile names its base and holds only what differs; the loader merges the chain.

The shipped profiles load to exactly the effective values they had when each still spelled out
every section (``effective_profiles.json``, recorded then): change a shipped profile on purpose and
record it again with ``load_profile(name).profile.model_dump(mode="json")``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from hilctl.config import list_profiles, load_profile
from hilctl.config.loader import merge, shipped_names
from hilctl.exceptions import ProfileError

EFFECTIVE = json.loads((Path(__file__).parent / "effective_profiles.json").read_text())


@pytest.mark.parametrize("name", shipped_names())
def test_shipped_profiles_keep_their_effective_values(name: str) -> None:
    assert load_profile(name).profile.model_dump(mode="json") == EFFECTIVE[name]


def test_the_sim_profiles_describe_the_arm_and_plant_once() -> None:
    """Only sim-nominal spells out the arm's model and the plant; sim-uncertain the non-ideal plant."""
    raw = {name: yaml.safe_load(load_profile(name).source_path.read_text()) for name in shipped_names()}
    sims = [n for n in raw if n.startswith("sim-")]
    assert [n for n in sims if "model" in raw[n].get("arm", {})] == ["sim-nominal"]
    assert [n for n in sims if "mass_scale" in raw[n].get("sim", {})] == ["sim-nominal", "sim-uncertain"]
    assert all(raw[n].get("extends") for n in sims if n != "sim-nominal")


def test_list_profiles_reads_each_own_description() -> None:
    descriptions = dict(list_profiles())
    assert len(set(descriptions.values())) == len(descriptions) == len(shipped_names())


def _write(path: Path, data: dict[str, object]) -> str:
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_a_user_profile_extends_a_shipped_one_and_set_applies_on_top(tmp_path: Path) -> None:
    f = _write(
        tmp_path / "mine.yaml",
        {"extends": "sim-uncertain", "description": "mine", "sim": {"seed": 7, "disturbance": None}},
    )
    p = load_profile(f, ["sim.mass_scale=2"]).profile
    assert (p.description, p.sim and p.sim.seed, p.sim and p.sim.disturbance) == ("mine", 7, None)
    assert p.sim is not None and (p.sim.mass_scale, p.sim.length_scale) == (2.0, 1.5)
    assert p.controller.kind == "eso-rbf" and p.controller.b_f == 200  # inherited through two bases


def test_a_base_beside_the_file_and_a_changed_kind_replace_whole(tmp_path: Path) -> None:
    base = yaml.safe_load(load_profile("sim-nominal").source_path.read_text())
    _write(tmp_path / "base.yaml", base)
    f = _write(tmp_path / "pd.yaml", {"extends": "base.yaml", "controller": {"kind": "pid", "kp": 2.0}})
    c = load_profile(f).profile.controller
    assert c.kind == "pid" and c.kp == 2.0  # no eso-rbf field leaked in: that would be "unknown field"


def test_merge_rules() -> None:
    base = {"a": {"x": 1, "y": [1, 2]}, "k": {"kind": "p", "g": 1}, "n": {"v": 1}}
    over = {"a": {"y": [3]}, "k": {"kind": "q", "h": 2}, "n": None}
    assert merge(base, over) == {"a": {"x": 1, "y": [3]}, "k": {"kind": "q", "h": 2}, "n": None}
    assert base["a"] == {"x": 1, "y": [1, 2]}  # the base is not changed


@pytest.mark.parametrize(
    ("extends", "message"),
    [
        ("no-such-profile", "extends: 'no-such-profile' is neither a shipped profile"),
        (3, "extends: a profile name or a file path, got 3"),
        ("", "extends: a profile name or a file path, got ''"),
    ],
)
def test_a_bad_base_is_named(tmp_path: Path, extends: object, message: str) -> None:
    f = _write(tmp_path / "p.yaml", {"extends": extends, "description": "x"})
    with pytest.raises(ProfileError, match="p.yaml: " + message.replace("(", r"\(")):
        load_profile(f)


def test_a_cycle_is_named(tmp_path: Path) -> None:
    _write(tmp_path / "a.yaml", {"extends": "b.yaml"})
    f = _write(tmp_path / "b.yaml", {"extends": "a.yaml"})
    with pytest.raises(ProfileError, match=r"a.yaml: extends: 'b.yaml' closes a cycle \(b.yaml -> a.yaml -> b.yaml\)"):
        load_profile(f)


def test_an_error_in_the_merged_profile_names_the_field(tmp_path: Path) -> None:
    f = _write(tmp_path / "p.yaml", {"extends": "sim-nominal", "sim": {"mass_scal": 2}})
    with pytest.raises(ProfileError, match="p.yaml: sim.mass_scal: unknown field"):
        load_profile(f)


def test_an_error_from_a_base_names_the_base(tmp_path: Path) -> None:
    base = yaml.safe_load(load_profile("sim-nominal").source_path.read_text())
    base["sim"]["mass_scal"] = 2  # the base's mistake
    _write(tmp_path / "base.yaml", base)
    f = _write(tmp_path / "p.yaml", {"extends": "base.yaml", "deployment": {"rate_hx": 500}})
    with pytest.raises(ProfileError) as caught:
        load_profile(f)
    lines = str(caught.value).splitlines()
    assert f"{f}: sim.mass_scal: unknown field (from base.yaml)" in lines, lines
    assert f"{f}: deployment.rate_hx: unknown field" in lines, lines  # the child's own: no note
    with pytest.raises(ProfileError) as caught:  # a --set replaces the base's value: the note goes
        load_profile(f, ["sim={mass_scal: 3}", "deployment.rate_hx=1"])
    assert "(from base.yaml)" not in str(caught.value) and "sim.mass_scal: unknown field" in str(caught.value)
