"""`primo compare --k` and `--models`: the k ablation pre-trains the MCP sets it needs at the
grid's budget, then transfers each; --models pre-trains each model's set (hierarchical and
option-critic among them) or adds Scratch; a second call keeps them; bad flags name themselves."""
import json

from conftest import REPO
from imitation.learning import primitive_set as psets
from primo import cli

TINY = ["--override", "num_envs=4", "--override", "steps_per_env=16", "--override", "minibatch=32"]
PRE = ["--pretrain-override", "num_envs=4", "--pretrain-override", "steps_per_env=16",
       "--pretrain-override", "minibatch=32"]
EVAL = ["--episodes", "2", "--eval-envs", "2"]


def primo(capsys, *args):
    capsys.readouterr()
    code = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_the_k_ablation_pretrains_its_sets_then_transfers_each(capsys, tmp_path):
    out = tmp_path / "cmp"
    grid = ["compare", "--tasks", "heading", "--k", "2,3", "--characters", "humanoid", "--clips",
            REPO / "data_fixtures" / "humanoid" / "walk.json", "--budget", "64", "--seeds", "0", "--out", out,
            "--no-progress", *TINY, *PRE, *EVAL]
    code, text, err = primo(capsys, *grid)
    assert code == 0, err
    for k in (2, 3):
        manifest = psets.read_manifest(out / "sets" / f"mcp_k{k}_humanoid" / "primitives")
        assert (manifest["policy"], manifest["k"], manifest["budget"], manifest["samples"]) == ("mcp", k, 64, 64)
    saved = json.loads((out / "manifest.json").read_text())
    assert [(p["k"], p["config"]["policy_options"]["k"]) for p in saved["pretrained"]] == [(2, 2), (3, 3)]
    assert all(p["training_minutes"] is not None for p in saved["pretrained"])
    assert [r["primitive_set"] for r in saved["runs"]] == [
        str(out / "sets" / f"mcp_k{k}_humanoid" / "primitives") for k in (2, 3)]
    rows = (out / "table2.csv").read_text().splitlines()[1:]
    assert [r.split(",")[3:5] for r in rows] == [["mcp", "2"], ["mcp", "3"]]   # one column per k
    code, again, err = primo(capsys, *grid)   # all there: nothing pre-trained or trained again
    assert code == 0 and again == text, err
    assert all(p["training_minutes"] is None for p in json.loads((out / "manifest.json").read_text())["pretrained"])
    code, _, err = primo(capsys, *[a if a != "64" else "128" for a in grid])
    assert code == 1 and "mcp_k2_humanoid: holds a set of the humanoid (mcp, k 2, budget 64), not of the humanoid (mcp, k 2, budget 128)" in err


def test_k_ablation_flags_are_checked(capsys, tmp_path):
    base = ["compare", "--tasks", "heading", "--budget", "64", "--out", tmp_path / "x"]
    for extra, message in ((["--k", "4"], "--k: give --characters"),
                           (["--models", "moe"], "--models: give --characters"),
                           (["--models", "nope", "--characters", "ant"], "--models: unknown model 'nope'"),
                           (["--k", "4", "--models", "moe", "--characters", "ant"], "--k: the k ablation is MCP's"),
                           (["--k", "4", "--characters", "humanoid"], "the humanoid pre-trains by imitation: give its clips"),
                           (["--k", "4,4", "--characters", "ant"], "--k: each k once"),
                           (["--k", "four", "--characters", "ant"], "--k: whole numbers"),
                           (["--sets", "humanoid", "--characters", "ant"], "--characters: for pre-training sets"),
                           (["--k", "4", "--characters", "ant"], "no preset 'mcp_ant' for mcp on the ant"),
                           (["--k", "4", "--characters", "biped", "--clips", REPO / "data_fixtures" / "humanoid",
                             "--pretrain-override", "k=3"], "--pretrain-override k: unknown or fixed setting")):
        code, _, err = primo(capsys, *base, *extra)
        assert code == 1 and message in err, (extra, err)


def test_models_pretrains_each_models_set_and_adds_scratch(capsys, tmp_path):
    out = tmp_path / "cmp"
    clips = [REPO / "data_fixtures" / "humanoid" / f"{name}.json" for name in ("walk", "turn_left_slow")]
    code, _, err = primo(capsys, "compare", "--tasks", "heading", "--models", "scratch,hierarchical,option_critic",
                         "--characters", "humanoid", "--clips", *clips, "--budget", "64", "--seeds", "0", "--out", out,
                         "--no-progress", *TINY, *PRE, "--pretrain-override", "minibatch=32", *EVAL)
    assert code == 0, err
    hierarchical = psets.read_manifest(out / "sets" / "hierarchical_humanoid" / "primitives")
    assert hierarchical["k"] == 2 and hierarchical["samples"] == 128   # one primitive per clip, 64 steps each
    assert psets.read_manifest(out / "sets" / "option_critic_humanoid" / "primitives")["k"] == 8
    rows = (out / "table2.csv").read_text().splitlines()[1:]
    assert sorted(r.split(",")[3] for r in rows) == ["hierarchical", "option_critic", "scratch"]
    saved = json.loads((out / "manifest.json").read_text())
    assert [p["model"] for p in saved["pretrained"]] == ["hierarchical", "option_critic"]


def test_a_model_without_a_preset_for_a_character_is_skipped(tmp_path):
    from imitation.learning.comparison import pretrained_sets
    sets, skipped = pretrained_sets(["trex"], ["hierarchical"], 64, tmp_path, [REPO / "data_fixtures" / "trex"])
    assert sets == [] and skipped == ["hierarchical_trex"] and not (tmp_path / "sets").exists()   # Table 8: no T-Rex
