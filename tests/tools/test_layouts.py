import json

import mujoco

from icwm_mj.envs import make
from icwm_mj.io import sha256_file
from icwm_mj.scenes.layout import Layout
from icwm_mj.scenes.shifts import apply_shifts
from icwm_mj.scenes.defaults import two_door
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
