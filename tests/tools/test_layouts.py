import json

import mujoco

from icwm_mj.envs import make
from icwm_mj.io import sha256_file
from icwm_mj.scenes.defaults import two_door
from icwm_mj.scenes.layout import Layout
from icwm_mj.scenes.shifts import apply_shifts
from tools.layouts import main


def test_list_names_every_env_and_shift(capsys):
    assert main(["--list"]) == 0
    out = capsys.readouterr().out
    for word in ("navigation", "give_way", "two_door", "stretched", "rotated", "mirror", "wrapped",
                 "anti_causal", "easy"):
        assert word in out


def test_composed_shifts_write_spec_mjcf_png_and_manifest(tmp_path, capsys):
    assert main(["--env", "two_door", "--shift", "rotated", "--shift", "mirror", "--out", str(tmp_path)]) == 0
    stem = tmp_path / "two_door_rotated_mirror"
    lay = Layout.load(f"{stem}.toml")
    assert lay == apply_shifts(two_door(), ["rotated", "mirror"])
    model = mujoco.MjModel.from_xml_path(f"{stem}.xml")
    assert model.body("door_red/body") is not None and model.nq == 2 * 3 + 2
    assert open(f"{stem}.png", "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    manifest = json.loads(open(f"{stem}.json").read())
    assert manifest["layout_hash"] == lay.hash
    for entry in manifest["files"].values():
        assert sha256_file(tmp_path / entry["path"]) == entry["sha256"]
    make("two_door", layout=f"{stem}.toml")


def test_a_user_spec_builds_and_a_malformed_one_names_the_field(tmp_path, capsys):
    user = two_door(red_row=1, blue_row=3).replace(name="mine")
    spec = user.save(tmp_path / "mine.toml")
    assert main(["--spec", str(spec), "--out", str(tmp_path / "o")]) == 0
    assert (tmp_path / "o" / "two_door_mine.png").exists()
    bad = spec.read_text().replace('color = "blue"', 'color = "green"')
    (tmp_path / "bad.toml").write_text(bad)
    capsys.readouterr()
    assert main(["--spec", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "x")]) == 2
    assert "doors[1].color" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()                                    # nothing half-written
    (tmp_path / "bad2.toml").write_text(spec.read_text().replace("n_agents = 2", "n_agents = 2.5"))
    assert main(["--spec", str(tmp_path / "bad2.toml")]) == 2
    assert "'n_agents'" in capsys.readouterr().err


def test_gallery_writes_every_default_and_shift(tmp_path, capsys):
    assert main(["--gallery", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    assert len(names) == 3 + 7 and "two_door_anti_causal.png" in names and "give_way_easy.png" in names


def _spec_file(tmp_path, **changes):
    import tomli_w

    from icwm_mj.scenes.defaults import navigation
    d = navigation(2).to_dict()
    d.update(changes)
    path = tmp_path / "spec.toml"
    path.write_text(tomli_w.dumps(d))
    return path


def test_a_name_cannot_write_outside_out(tmp_path, capsys):
    spec = _spec_file(tmp_path, name="../escape")
    assert main(["--spec", str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "'name'" in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.rglob("*escape*")) and not (tmp_path / "out").exists()


def test_bad_specs_exit_2_with_one_line_in_seconds(tmp_path, capsys):
    import time
    cases = [dict(n_agents=10**18), dict(n_agents=100), dict(agent_radius=1e-12),
             dict(bounds={"lo": [-1e300, -1e300], "hi": [1e300, 1e300]}),
             dict(spawn=[{"lo": [0.0, 0.0], "hi": [0.05, 0.05]}], n_agents=3)]
    for changes in cases:
        spec = _spec_file(tmp_path, **changes)
        capsys.readouterr()
        t0 = time.perf_counter()
        assert main(["--spec", str(spec), "--out", str(tmp_path / "o")]) == 2, changes
        assert time.perf_counter() - t0 < 5.0, changes
        err = capsys.readouterr().err
        assert err.startswith("error: layout field '") and len(err.strip().splitlines()) == 1, err
    for bad in (tmp_path / "missing.toml", tmp_path):                      # unreadable: still one line
        assert main(["--spec", str(bad)]) == 2
        assert capsys.readouterr().err.startswith("error: ")
    assert not (tmp_path / "o").exists()


def test_the_layout_manifest_is_self_hashed(tmp_path):
    from icwm_mj.io import ManifestError, read_manifest
    assert main(["--env", "give_way", "--out", str(tmp_path)]) == 0
    path = tmp_path / "give_way_default.json"
    assert read_manifest(path, format="icwm-mj/layout")["env"] == "give_way"
    path.write_text(path.read_text().replace('"give_way"', '"navigation"'))
    try:
        read_manifest(path)
    except ManifestError as err:
        assert err.field == "env"
    else:
        raise AssertionError("an edited manifest loaded")
