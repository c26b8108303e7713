"""Retargeting real mocap as users bring it: the presets' guess from joint names, skeletons
without toes, ``primo retarget DIR OUTDIR``, and every file of the shared locomotion corpus
(CMU cgspeed, CMU on iClone's Character Creator rig, Bandai Namco) onto the humanoid and the biped."""
import csv
import json
import re
import subprocess
import sys

import numpy as np
import pytest

import motion
import retarget
from conftest import MOTIONS, REPO, needs_shared
from motion import characters
from motion import quaternion as quat
from retarget import joint_maps
from retarget.quality import Thresholds, foot_bottoms

LOCOMOTION = MOTIONS / "locomotion"
CORPUS = sorted(LOCOMOTION.glob("*.bvh"))
WALK = REPO / "data_fixtures" / "walk_cycle.bvh"
HUMANOID, BIPED = characters.load("humanoid"), characters.load("biped")


def bvh_header(joints: list[tuple[str, str | None]]) -> str:
    """A BVH with one still frame for ``joints`` (name, parent name), parents first: enough for
    the guess, which reads joint names only."""
    children: dict[str | None, list[str]] = {}
    for name, parent in joints:
        children.setdefault(parent, []).append(name)
    lines, channels = [], 0

    def joint(name: str, depth: int) -> None:
        nonlocal channels
        pad = "  " * depth
        root = depth == 0
        lines.append(f"{pad}{'ROOT' if root else 'JOINT'} {name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET 0 {0 if root else 1} 0")
        lines.append(f"{pad}  CHANNELS {6 if root else 3}" + (" Xposition Yposition Zposition" if root else "")
                     + " Zrotation Xrotation Yrotation")
        channels += 6 if root else 3
        for c in children.get(name, []):
            joint(c, depth + 1)
        if not children.get(name):
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET 0 1 0", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    joint(children[None][0], 0)
    frame = " ".join(["0"] * channels)
    return "HIERARCHY\n" + "\n".join(lines) + f"\nMOTION\nFrames: 1\nFrame Time: 0.0333333\n{frame}\n"


def chain(*names: str, parent: str | None = None) -> list[tuple[str, str | None]]:
    out = []
    for n in names:
        out.append((n, parent))
        parent = n
    return out


def sides(make) -> list[tuple[str, str | None]]:
    return make("L", "Left") + make("R", "Right")


RIGS = {
    "cmu": chain("Hips") + sides(lambda s, side: chain(f"{s}HipJoint", f"{side}UpLeg", f"{side}Leg", f"{side}Foot",
                                                         f"{side}ToeBase", parent="Hips"))
    + chain("LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head", parent="Hips")
    + sides(lambda s, side: chain(f"{side}Shoulder", f"{side}Arm", f"{side}ForeArm", f"{side}Hand", parent="Spine1")),
    # Mixamo's names carry a namespace the matching ignores.
    "mixamo": [(f"mixamorig:{n}", p and f"mixamorig:{p}") for n, p in
               chain("Hips", "Spine", "Spine1", "Spine2", "Neck", "Head")
               + sides(lambda s, side: chain(f"{side}Shoulder", f"{side}Arm", f"{side}ForeArm", f"{side}Hand",
                                             parent="Spine2"))
               + sides(lambda s, side: chain(f"{side}UpLeg", f"{side}Leg", f"{side}Foot", f"{side}ToeBase",
                                             parent="Hips"))],
    "bandai": chain("joint_Root", "Hips", "Spine", "Chest", "Neck", "Head")
    + sides(lambda s, side: chain(f"Shoulder_{s}", f"UpperArm_{s}", f"LowerArm_{s}", f"Hand_{s}", parent="Chest"))
    + sides(lambda s, side: chain(f"UpperLeg_{s}", f"LowerLeg_{s}", f"Foot_{s}", f"Toes_{s}", parent="Hips")),
    "iclone": chain("CC_Base_Hip", "CC_Base_Pelvis")
    + sides(lambda s, side: chain(f"CC_Base_{s}_Thigh", f"CC_Base_{s}_Calf", f"CC_Base_{s}_Foot",
                                  f"CC_Base_{s}_ToeBase", parent="CC_Base_Pelvis"))
    + chain("CC_Base_Waist", "CC_Base_Spine01", "CC_Base_Spine02", "CC_Base_NeckTwist01", "CC_Base_NeckTwist02",
            "CC_Base_Head", parent="CC_Base_Hip")
    + sides(lambda s, side: chain(f"CC_Base_{s}_Clavicle", f"CC_Base_{s}_Upperarm", f"CC_Base_{s}_Forearm",
                                  f"CC_Base_{s}_Hand", parent="CC_Base_Spine02")),
}


@pytest.mark.parametrize("preset", sorted(RIGS))
def test_each_preset_is_guessed_from_its_header(preset):
    skeleton = motion.parse_bvh(bvh_header(RIGS[preset])).skeleton
    assert joint_maps.guess_preset(skeleton) == preset
    roles = joint_maps.resolve(skeleton, preset)
    assert set(roles.points) == set(joint_maps.ROLES) and roles.toe_notes == ()
    # Without its toes the same rig is still guessed, and its toes come from the feet's End Sites.
    toeless = [(n, p) for n, p in RIGS[preset] if not re.search("Toe", n)]
    skeleton = motion.parse_bvh(bvh_header(toeless)).skeleton
    assert joint_maps.guess_preset(skeleton) == preset
    roles = joint_maps.resolve(skeleton, preset)
    assert all(roles.points[t] >= skeleton.num_joints for t in joint_maps.TOE_ROLES)
    assert all("End Site" in n for n in roles.toe_notes) and len(roles.toe_notes) == 2


def test_an_unknown_rig_names_the_closest_preset_and_what_is_missing():
    rig = [(n.replace("UpperLeg", "Thigh"), p and p.replace("UpperLeg", "Thigh")) for n, p in RIGS["bandai"]]
    with pytest.raises(ValueError) as e:
        joint_maps.guess_preset(motion.parse_bvh(bvh_header(rig)).skeleton)
    msg = str(e.value)
    assert "closest, 'bandai'" in msg and "left_hip, " in msg and "right_hip" in msg and "TOML" in msg


def without_toes(text: str, keep_end_site: bool) -> str:
    """walk_cycle.bvh's text with its (channel-less) toe joints removed: each foot then ends in
    an End Site at the toe's place, or in nothing. The motion lines stay as they are."""
    toe = re.compile(r"JOINT (Left|Right)Toe\s*\{\s*OFFSET ([-\d. ]+?)\s*End Site\s*\{\s*OFFSET [-\d. ]+\s*\}\s*\}")
    assert len(toe.findall(text)) == 2
    return toe.sub(lambda m: f"End Site\n{{\nOFFSET {m.group(2)}\n}}" if keep_end_site else "", text)


def test_toeless_skeletons_take_the_toe_from_the_end_site_or_keep_the_foot_flat():
    text = WALK.read_text()
    full, q_full = retarget.retarget_with_quality(motion.parse_bvh(text))
    site_clip = motion.parse_bvh(without_toes(text, keep_end_site=True))
    assert "LeftToe" not in site_clip.joint_names
    site, q_site = retarget.retarget_with_quality(site_clip)
    # The End Site stands where the toe joint stood: the same retarget.
    np.testing.assert_allclose(site.qpos, full.qpos, atol=1e-9)
    assert [n.split(":")[0] for n in q_site.notes] == ["left_toe", "right_toe"]
    assert all("LeftFoot's End Site" in n or "RightFoot's End Site" in n for n in q_site.notes)

    flat, q_flat = retarget.retarget_with_quality(motion.parse_bvh(without_toes(text, keep_end_site=False)))
    assert all("kept flat" in n for n in q_flat.notes) and len(q_flat.notes) == 2
    assert not any(k.endswith("ankle_x") or k.endswith("ankle_y") for k in q_flat.limit_clipped)
    fk = HUMANOID.forward_kinematics(flat.qpos)
    for foot in HUMANOID.feet:
        q = fk["xquat"][:, HUMANOID.body_id(foot)]
        for axis in ((1.0, 0, 0), (0, 1.0, 0)):  # the foot's forward and lateral axes stay horizontal: flat
            np.testing.assert_allclose(quat.rotate(q, np.array(axis))[:, 2], 0.0, atol=1e-9)
    # The cost, measured: the ankles no longer follow the source's feet; knees, hips and the
    # upper body are solved as before.
    ankles = [HUMANOID.model.jnt_qposadr[HUMANOID.model.joint(h.name).id]
              for f in HUMANOID.feet for h in HUMANOID.hinges[f]]
    others = np.setdiff1d(np.arange(7, HUMANOID.model.nq), ankles)
    np.testing.assert_allclose(flat.qpos[:, others], full.qpos[:, others], atol=1e-9)
    assert np.abs(flat.qpos[:, ankles] - full.qpos[:, ankles]).max() > 0.1
    assert q_flat.foot_penetration < Thresholds().foot_penetration


def test_a_missing_limb_still_fails_with_the_roles_it_leaves_unmapped():
    text = re.sub(r"JOINT LeftLeg\b", "JOINT LeftShin", WALK.read_text())
    with pytest.raises(ValueError, match="left_knee"):
        retarget.retarget(motion.parse_bvh(text))


def primo(*args):
    return subprocess.run([sys.executable, "-m", "primo", *map(str, args)], capture_output=True, text=True, cwd=REPO)


def primo_here(capsys, *args) -> tuple[int, str, str]:
    """The CLI in this process (a subprocess costs ~1.5 s of imports): exit status, stdout, stderr."""
    from primo.cli import main
    capsys.readouterr()
    try:
        rc = main([str(a) for a in args])
    except SystemExit as e:  # --help, usage errors
        rc = e.code
    out, err = capsys.readouterr()
    return rc, out, err


def test_retarget_a_folder(tmp_path, capsys):
    src = tmp_path / "src"
    src.mkdir()
    (src / "walk.bvh").write_text(WALK.read_text())
    (src / "toeless.bvh").write_text(without_toes(WALK.read_text(), keep_end_site=True))
    (src / "keyframes.json").write_text((REPO / "data_fixtures" / "humanoid" / "walk.json").read_text())
    lines = WALK.read_text().splitlines()
    (src / "broken.bvh").write_text("\n".join(lines[:-3] + [lines[-3] + " 1"] + lines[-2:]) + "\n")
    (src / "README.md").write_text("not a clip\n")
    out = tmp_path / "out"
    r = primo("retarget", src, out, "--character", "biped", "--json")
    assert r.returncode == 1, r.stderr  # one input is broken
    assert "Traceback" not in r.stderr
    report = json.loads(r.stdout)
    status = {c["input"].rsplit("/", 1)[-1]: c for c in report["clips"]}
    assert sorted(status) == ["broken.bvh", "keyframes.json", "toeless.bvh", "walk.bvh"]
    assert status["broken.bvh"]["status"] == "failed" and re.search(r"broken\.bvh:\d+:", status["broken.bvh"]["reason"])
    assert status["keyframes.json"]["status"] == "written" and status["keyframes.json"]["quality"] is None
    # The synthetic walk's feet slide in the source itself (~1 m/s): listed, with the reason, not written.
    for name in ("walk.bvh", "toeless.bvh"):
        assert status[name]["status"] == "unclean" and "foot skating" in status[name]["reason"]
        assert status[name]["output"] is None
    assert any("End Site" in n for n in status["toeless.bvh"]["quality"]["notes"])
    assert sorted(p.name for p in out.iterdir()) == ["keyframes.npz", "retarget_report.csv"]
    assert characters.CharacterMotion.load(out / "keyframes.npz").character == "biped"
    with open(out / "retarget_report.csv") as f:
        rows = {row["input"]: row for row in csv.DictReader(f)}
    assert {k: v["status"] for k, v in rows.items()} == {k: v["status"] for k, v in status.items()}

    # --keep-unclean writes them too; the plain text lists every clip with a quality line.
    rc, stdout, _ = primo_here(capsys, "retarget", src, out, "--character", "biped", "--keep-unclean", "--no-progress")
    assert rc == 1
    assert (out / "walk.npz").is_file() and (out / "toeless.npz").is_file()
    assert re.search(r"UNCLEAN\s+walk\.bvh: \d+ frames, [\d.]+ s, map cmu: end effectors", stdout)
    assert "FAILED   broken.bvh" in stdout and "unclean: walk.bvh: foot skating" in stdout
    # A later run without it leaves OUT holding what its report calls written.
    (src / "broken.bvh").unlink()
    rc, stdout, err = primo_here(capsys, "retarget", src, out, "--character", "biped")
    assert rc == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["keyframes.npz", "retarget_report.csv"]
    assert "wrote 1 of 3 clips" in stdout


def test_retarget_folder_bad_input(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "a.npz").write_bytes(b"")
    cases = [((tmp_path / "nope", tmp_path / "o"), "no such file or folder"),
             ((tmp_path / "empty", tmp_path / "o"), "no clip files"),
             ((tmp_path, tmp_path / "a.npz"), "OUT must be a folder"),
             ((tmp_path, tmp_path / "new.npz"), "OUT must be a folder"),
             ((tmp_path, tmp_path), "another folder")]
    for (a, b), message in cases:
        rc, _, err = primo_here(capsys, "retarget", a, b)
        assert rc == 1 and message in err and "Traceback" not in err, (a, b, err)
    assert not (tmp_path / "o").exists()
    rc, stdout, _ = primo_here(capsys, "retarget", "--help")
    assert rc == 0
    for flag in ("--character", "--map", "--fps", "--units", "--up", "--layout", "--to", "--keep-unclean",
                 "--no-progress", "--json"):
        assert flag in stdout


# --- the shared locomotion corpus -----------------------------------------------------------

SOURCE_PRESET = {"cmu_": "cmu", "cmu-iclone_": "iclone", "bandai_": "bandai"}


def source_preset(path) -> str:
    return SOURCE_PRESET[next(p for p in sorted(SOURCE_PRESET, key=len, reverse=True) if path.name.startswith(p))]


@needs_shared(LOCOMOTION)
def test_the_corpus_is_all_there():
    assert len(CORPUS) == 51
    assert {source_preset(p) for p in CORPUS} == {"cmu", "iclone", "bandai"}


@needs_shared(LOCOMOTION)
def test_the_leading_tpose_frames_the_index_names_are_the_ones_dropped():
    rows = {m.group(1): m.group(0) for m in re.finditer(r"^\| `([^`]+\.bvh)` .*$", (LOCOMOTION / "INDEX.md").read_text(),
                                                         re.M)}
    assert sorted(rows) == [p.name for p in CORPUS]
    tpose = {name for name, row in rows.items() if "frame 0 is a T-pose" in row}
    assert len(tpose) == 15  # the cgspeed files and iClone's 007_03 and later
    for path in CORPUS:
        clip = motion.load_bvh(path)
        dropped = clip.num_frames - retarget.without_reference_pose(clip).num_frames
        assert dropped == (path.name in tpose), path.name


@needs_shared(LOCOMOTION)
@pytest.mark.parametrize("path", CORPUS, ids=[p.stem for p in CORPUS])
def test_every_corpus_file_retargets_cleanly_onto_the_humanoid_and_the_biped(path):
    # Whole files: the corpus retargets at ~0.1 s a file on the 2-core machine.
    clip = motion.load_bvh(path)
    assert joint_maps.guess_preset(clip.skeleton) == source_preset(path)
    human, q = retarget.retarget_with_quality(clip, "humanoid", fps=30)
    assert q.problems() == [], q.lines()
    assert q.notes == ()  # every rig of the corpus has toe joints
    # Nothing lost: the whole take but a leading T-pose frame.
    assert human.duration >= clip.duration - 2 * clip.frame_time - 1 / 30
    biped, qb = retarget.retarget_with_quality(clip, "biped", fps=30)
    assert biped.character == "biped" and qb == q
    np.testing.assert_array_equal(biped.qpos, retarget.drop_joints(human, "biped").qpos)
    # The biped's own feet stand on the ground as the humanoid's do.
    lowest = foot_bottoms(BIPED, BIPED.forward_kinematics(biped.qpos))
    assert lowest.min() > -Thresholds().foot_penetration
    np.testing.assert_allclose(lowest, foot_bottoms(HUMANOID, HUMANOID.forward_kinematics(human.qpos)), atol=1e-9)
