"""The bundled fixtures are what data_fixtures/make_fixtures.py authors, within float noise.

Not byte for byte: numpy's kernels differ between CPUs in the last bits (the fixtures were
first made on an Intel Xeon; an AMD EPYC printed 2.220446049e-16 where they had
2.081668171e-16). The files' text outside their numbers must be equal, and every number equal
within ATOL.
"""
import subprocess
import sys

import numpy as np

from conftest import REPO
from motion.formats import content_sha256, round_numbers, split_numbers

#: Metres, radians, centimetres, degrees and seconds alike: a thousandth of a millimetre or of a
#: degree, far below anything a motion means and far above what differs between CPUs (the
#: Intel-made files and this generator's output on AMD differ by the 1e-10 rounding at most).
ATOL = 1e-6


def test_fixtures_regenerate_within_tolerance(tmp_path):
    copy = tmp_path / "data_fixtures"
    copy.mkdir()
    for source in ("make_fixtures.py", "gait.py", "trex_gait.py"):
        (copy / source).write_text((REPO / "data_fixtures" / source).read_text())
    env_path = str(REPO)
    r = subprocess.run([sys.executable, str(copy / "make_fixtures.py")], capture_output=True, text=True,
                       env={"PYTHONPATH": env_path, "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr
    names = ["walk_cycle.bvh", "humanoid_wave.json"] + [f"{d}/{p.name}" for d in ("humanoid", "humanoid_long", "trex")
                                                         for p in (REPO / "data_fixtures" / d).glob("*.json")]
    assert len(names) == 14
    for name in names:
        made, bundled = (split_numbers((root / name).read_text()) for root in (copy, REPO / "data_fixtures"))
        assert made[0] == bundled[0], f"{name}: the text around the numbers differs"
        assert made[1].shape == bundled[1].shape and len(made[1]) > 100, name
        worst = float(np.max(np.abs(made[1] - bundled[1])))
        assert worst <= ATOL, f"{name}: a number differs by {worst:.3g} (tolerance {ATOL})"
        # Written rounded: no float noise such as 2.2e-16 or -0 is left to flip between CPUs.
        assert not np.any((made[1] != 0) & (np.abs(made[1]) < 1e-10)), name
        assert not np.any((made[1] == 0) & np.signbit(made[1])), f"{name}: -0 written"
        assert content_sha256(copy / name) == content_sha256(REPO / "data_fixtures" / name), name


def test_round_numbers_leaves_names_and_integers_alone():
    text = 'ROOT Bip01\n{ OFFSET -0.0 2.220446049e-16 92.123456789012 }\nCHANNELS 6\n"joint_1": [-1e-17, 0.5]'
    assert round_numbers(text, 10) == 'ROOT Bip01\n{ OFFSET 0 0 92.12345679 }\nCHANNELS 6\n"joint_1": [0, 0.5]'


def test_content_hash_ignores_float_noise_and_sees_real_changes(tmp_path):
    base = "Frames: 2\nFrame Time: 0.0333333333\n0.1 0.2 -0.0\n0.3 0.4 0.5\n"
    a, b, c, d = (tmp_path / f"{n}.bvh" for n in "abcd")
    a.write_text(base)
    b.write_text(base.replace("0.2 -0.0", "0.2000000000000001   2.2e-16"))   # noise and spacing
    c.write_text(base.replace("0.4", "0.4002"))                            # a real change of 2e-4
    d.write_text(base.replace("Frames", "Frame"))                          # a change of a name
    assert content_sha256(a) == content_sha256(b)
    assert len({content_sha256(p) for p in (a, c, d)}) == 3
