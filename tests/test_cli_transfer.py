"""``primo transfer`` and ``primo compare`` end to end at tiny budgets (4 environments x 16 steps
per iteration, 128 steps; evaluations of 2 episodes in 2 environments), their figures against
``evaluate_gating`` called here, and their bad input (one line naming the flag or folder, exit 1)."""
import json
import shutil

import numpy as np
import pytest

from conftest import REPO, SHARED, needs_shared
from imitation.learning.config import PPOConfig
from imitation.learning.pretrain import pretrain
from imitation.learning.runlog import read_metrics
from imitation.learning.transfer import evaluate_gating
from primo import cli

CLIPS = [REPO / "data_fixtures" / "humanoid" / "walk.json"]
# Tuned primitives with a large Adam step: two seeds' policies then differ, so the spread is real.
TINY = ["--override", "num_envs=4", "--override", "steps_per_env=16", "--override", "minibatch=32",
        "--override", "epochs=2", "--override", "optimizer=adam", "--override", "policy_lr=3e-3"]
EVAL = ["--episodes", "2", "--eval-envs", "2"]
TINY_OVERRIDES = {"num_envs": 4, "steps_per_env": 16, "minibatch": 32, "epochs": 2, "optimizer": "adam",
                  "policy_lr": 3e-3}


def primo(capsys, *args):
    """``primo ARGS`` in this process: (exit code, stdout, stderr)."""
    capsys.readouterr()
    try:
        code = cli.main([str(a) for a in args])
    except SystemExit as e:  # argparse's usage errors and --help
        code = e.code
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def primitive_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("pretrain")
    pretrain("humanoid", CLIPS, PPOConfig(num_envs=4, steps_per_env=16, minibatch=32, budget=64,
                                          policy_options={"k": 4}), out, progress=False)
    return out   # a pretrain run folder: `primo transfer --from` takes it for its primitives/


@pytest.fixture(scope="module")
def runs(primitive_set, tmp_path_factory):
    """Two seeds of one configuration, trained by `primo transfer --json`: {seed: (folder, output)}."""
    root = tmp_path_factory.mktemp("transfer")
    out = {}
    for seed in (0, 1):
        folder = root / f"seed_{seed}"
        code = cli.main(["transfer", "--task", "heading", "--from", str(primitive_set), "--out", str(folder),
                         "--mode", "gating+primitives", "--budget", "128", "--seed", str(seed), "--no-progress",
                         "--json", *TINY, *EVAL])
        assert code == 0
        out[seed] = folder
    return out


def test_transfer_trains_and_prints_its_evaluation(primitive_set, runs, capsys, tmp_path):
    folder = runs[0]
    manifest = json.loads((folder / "gating" / "manifest.json").read_text())
    assert (manifest["task"], manifest["seed"], manifest["samples"], manifest["mode"]) == ("heading", 0, 128,
                                                                                          "gating+primitives")
    assert manifest["overrides"]["policy_lr"] == 3e-3 and manifest["primitive_set"]["path"].endswith("primitives")
    expected = evaluate_gating(folder / "gating", episodes=2, num_envs=2, seed=1, random_baseline=True)
    # --resume of the finished run: trains nothing more, re-exports, prints the table
    code, out, err = primo(capsys, "transfer", "--task", "heading", "--from", primitive_set, "--out", folder,
                           "--mode", "gating+primitives", "--budget", "128", "--seed", "0", "--resume",
                           "--no-progress", *TINY, *EVAL)
    assert code == 0, err
    lines = out.splitlines()
    assert "128 environment steps of heading" in lines[0] and "seed 0" in lines[0]
    policy, random = (next(line.split() for line in lines if line.startswith(n)) for n in ("policy", "random"))
    assert float(policy[1]) == pytest.approx(expected["mean_reward_per_step"], abs=5e-4)
    assert float(policy[2]) == pytest.approx(expected["mean_episode_length"], abs=0.05)
    assert float(random[1]) == pytest.approx(expected["random"]["mean_reward_per_step"], abs=5e-4)
    assert float(policy[1]) != float(random[1])


def test_compare_gives_the_mean_and_sample_std_over_seeds(runs, capsys, tmp_path):
    plot = tmp_path / "curves.png"
    code, out, err = primo(capsys, "compare", runs[0], runs[1], *EVAL, "--plot", plot, "--json")
    assert code == 0, err
    result = json.loads(out)
    (cell,) = result["cells"]
    rewards = [evaluate_gating(runs[s] / "gating", episodes=2, num_envs=2, seed=1)["mean_reward_per_step"]
               for s in (0, 1)]
    assert rewards[0] != pytest.approx(rewards[1])   # the seeds differ: the spread is measured, not zero
    summary = cell["summary"]["reward_per_step"]
    assert summary["mean"] == pytest.approx(np.mean(rewards), rel=1e-9)
    assert summary["std"] == pytest.approx(np.std(rewards, ddof=1), rel=1e-6)
    assert (cell["seeds"], cell["budget"], cell["task"], cell["character"], cell["model"], cell["k"], cell["mode"]) \
        == ([0, 1], 128, "heading", "humanoid", "mcp", 4, "gating+primitives")
    random = evaluate_gating(runs[0] / "gating", episodes=2, num_envs=2, seed=1, random_baseline=True)["random"]
    assert cell["random"]["reward_per_step"] == pytest.approx(random["mean_reward_per_step"], rel=1e-9)
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the curves read at 25/50/100% of the 128 steps: before the first iteration (64 steps), the
    # first iteration's reward, the last's; means and sample stds over the seeds
    firsts, lasts = ([read_metrics(runs[s] / "metrics.csv")[i]["reward"] for s in (0, 1)] for i in (0, 1))
    speed = cell["learning_speed"]
    assert speed["0.25"] == {"mean": None, "std": None}
    assert speed["0.5"]["mean"] == pytest.approx(np.mean(firsts)) and speed["1.0"]["mean"] == pytest.approx(np.mean(lasts))
    assert speed["1.0"]["std"] == pytest.approx(np.std(lasts, ddof=1))

    from imitation.learning import comparison
    steps, mean, std = comparison.mean_curve([comparison.read_run(runs[s]) for s in (0, 1)])
    curves = [[r["reward"] for r in read_metrics(runs[s] / "metrics.csv")] for s in (0, 1)]
    assert list(steps) == [64, 128] and np.allclose(mean, np.mean(curves, axis=0))
    assert np.allclose(std, np.std(curves, axis=0, ddof=1))

    code, _, err = primo(capsys, "compare", runs[0], runs[1], "--episodes", "3", "--eval-envs", "2")
    assert code == 0 and err.count("evaluating") == 2, err   # another spec: evaluated, kept beside the first
    code, out, err = primo(capsys, "compare", runs[0], runs[1], *EVAL)   # the table, from the cached evaluations
    assert code == 0 and "evaluating" not in err, err
    row = next(line for line in out.splitlines() if line.startswith("| heading: humanoid"))
    assert f"{np.mean(rewards):.3f} ± {np.std(rewards, ddof=1):.3f} (2 seeds)" in row and "| 128 |" in row
    assert "mcp k=4 (" in out and "gating+primitives" in out
    speed_row = next(line for line in out.splitlines() if line.startswith("| heading: humanoid | mcp k=4"))
    assert speed_row.startswith("| heading: humanoid | mcp k=4") and speed_row.split(" | ")[2] == "-"
    assert f"{np.mean(lasts):.3f} ± {np.std(lasts, ddof=1):.3f} |" in speed_row


def test_compare_refuses_what_it_cannot_compare(primitive_set, runs, capsys, tmp_path):
    other_budget = tmp_path / "budget_64"
    code, _, err = primo(capsys, "transfer", "--task", "heading", "--from", primitive_set, "--out", other_budget,
                         "--mode", "gating+primitives", "--budget", "64", "--seed", "2", "--no-progress", *TINY, *EVAL)
    assert code == 0, err
    twin = tmp_path / "twin"
    shutil.copytree(runs[0], twin)
    from imitation.learning.transfer import train_transfer
    unfinished = tmp_path / "unfinished"
    train_transfer("heading", primitive_set / "primitives", unfinished, budget=128, overrides=TINY_OVERRIDES,
                   on_iteration=lambda row: True)
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "checkpoint.safetensors").write_bytes(b"")
    for folders, message in [([tmp_path / "missing"], "missing: no such run folder"),
                             ([tmp_path], "not a finished transfer run"),
                             ([unfinished], "an unfinished transfer run (no gating/manifest.json; 64 of 128 steps)"),
                             ([broken], "checkpoint.safetensors: not a primo checkpoint"),
                             ([primitive_set], "a pre-training run (task imitation), not a transfer run"),
                             ([runs[0], other_budget], "runs of different budgets in one row"),
                             ([runs[0], twin], "two runs of one configuration with seed 0"),
                             ([runs[0], runs[0]], "given twice")]:
        code, out, err = primo(capsys, "compare", *folders, *EVAL)
        assert code == 1 and message in err and len(err.strip().splitlines()) == 1, (message, err)
        assert folders[-1].name in err and out == ""
    code, _, err = primo(capsys, "compare", runs[0], "--plot", tmp_path / "curves.jpg")
    assert code == 1 and "--plot" in err


def test_compare_trains_a_grid_and_resumes_it(primitive_set, capsys, tmp_path):
    """heading over the humanoid set (holdout is the Ant's: skipped), two seeds; a second call
    trains only what the first left unfinished."""
    from imitation.learning.transfer import train_transfer
    out = tmp_path / "cmp"
    grid = ["compare", "--tasks", "heading,holdout", "--sets", primitive_set, "scratch:humanoid", "--seeds", "0", "1",
            "--budget", "128", "--out", out, "--no-progress", *TINY, *EVAL]
    half = out / "heading_humanoid" / primitive_set.name / "seed_1"
    stopped = train_transfer("heading", primitive_set / "primitives", half, budget=128, seed=1, overrides=TINY_OVERRIDES,
                             on_iteration=lambda row: True)
    assert stopped["stopped"] and stopped["samples"] == 64
    code, out_text, err = primo(capsys, *grid)
    assert code == 0, err
    manifest = json.loads((out / "manifest.json").read_text())
    assert [(r["task"], r["primitive_set"], r["seed"]) for r in manifest["runs"]] == \
        [("heading", str(primitive_set / "primitives"), 0), ("heading", str(primitive_set / "primitives"), 1),
         ("heading", "scratch:humanoid", 0), ("heading", "scratch:humanoid", 1)]
    assert manifest["runs"][2]["folder"].endswith("heading_humanoid/scratch/seed_0")
    assert all(r["training_minutes"] is not None for r in manifest["runs"]) and "primo transfer --task heading" in \
        manifest["runs"][0]["command"]
    resumed = read_metrics(half / "metrics.csv")
    assert [r["samples"] for r in resumed] == [64, 128]   # continued from its checkpoint, not restarted
    table = (out / "table2.md").read_text()
    assert "| heading: humanoid | 128 |" in table and "holdout" not in table and "(2 seeds)" in table
    rows = (out / "table2.csv").read_text().splitlines()
    assert len(rows) == 3 and rows[1].startswith("heading,humanoid,scratch,scratch,")   # the paper's column order
    assert "| heading: humanoid | 0.965 ± 0.010 | 0.970 ± 0.003 |" in table   # the paper's figures beside
    assert (out / "curves" / "heading_humanoid.png").read_bytes()[:4] == b"\x89PNG"
    weights = (out / "heading_humanoid" / primitive_set.name / "seed_0" / "gating" / "gating.safetensors").read_bytes()
    code, again, err = primo(capsys, *grid)   # everything finished: nothing trained, the same table
    assert code == 0 and again == out_text, err
    kept = json.loads((out / "manifest.json").read_text())["runs"]
    assert all(r["training_minutes"] is None for r in kept)   # nothing trained by this call, but the runs'
    assert [r["iteration_minutes"] for r in kept] == [r["iteration_minutes"] for r in manifest["runs"]]  # own time
    assert all(r["iteration_minutes"] > 0 for r in kept)
    assert (out / "heading_humanoid" / primitive_set.name / "seed_0" / "gating" / "gating.safetensors").read_bytes() \
        == weights
    code, _, err = primo(capsys, *grid[:-len(TINY) - len(EVAL)], "--budget", "256", *EVAL)
    assert code == 1 and "holds a finished run of heading, seed 0, budget 128" in err
    code, _, err = primo(capsys, "compare", "--tasks", "heading", "--sets", primitive_set, "--budget", "64")
    assert code == 1 and "--out missing" in err
    code, _, err = primo(capsys, "compare", "--tasks", "holdout", "--sets", primitive_set, "--budget", "64",
                         "--out", tmp_path / "none")
    assert code == 1 and "no run: no set is of a character" in err


@pytest.mark.parametrize("args, message", [
    (["--task", "juggle"], "--task: unknown transfer task 'juggle'"),
    (["--task", "holdout"], "--primitive-set: the set is for the humanoid"),
    (["--override", "learning_rate=1"], "--override learning_rate: unknown or fixed setting"),
    (["--override", "num_envs=0"], "--override num_envs: num_envs must be at least 1"),
    (["--preset", "no_such_preset"], "--preset: unknown preset"),
    (["--preset", "no_such_file.toml"], "--preset: no_such_file.toml: no such preset file"),
    (["--episodes", "0"], "--episodes: must be at least 1"),
    (["--primitive-set", "scratch:ant"], "--primitive-set: task 'heading' is for humanoid, biped, trex, not the ant"),
    (["--primitive-set", "scratch:humanoid", "--mode", "gating+primitives"], "--mode: Scratch trains its whole"),
])
def test_transfer_bad_input_names_the_flag(primitive_set, capsys, tmp_path, args, message):
    request = {"--task": "heading", "--primitive-set": primitive_set, **dict(zip(args[::2], args[1::2]))}
    flat = [x for kv in request.items() for x in kv]
    code, out, err = primo(capsys, "transfer", "--out", tmp_path / "run", *flat)
    assert code == 1 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "run" / "checkpoint.safetensors").exists()


def test_transfer_takes_a_toml_preset_as_overrides(tmp_path):
    from primo.commands.transfer_commands import preset_and_overrides
    preset = tmp_path / "mine.toml"
    preset.write_text("policy_lr = 1e-4\nnum_envs = 8\nbudget = 5\n")
    name, overrides = preset_and_overrides(str(preset), {"num_envs": 4})
    assert name == "fast_transfer" and overrides["policy_lr"] == 1e-4 and overrides["num_envs"] == 4
    assert "budget" not in overrides and "policy" not in overrides
    preset.write_text("learning_rate = 1\n")
    with pytest.raises(ValueError, match="--preset: .*mine.toml: unknown key 'learning_rate'"):
        preset_and_overrides(str(preset), {})


def test_every_flag_has_help():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name in ("transfer", "compare"):
        for action in sub.choices[name]._actions:
            assert action.help, (name, action.option_strings)


@needs_shared(SHARED / "paper" / "mcp_supplementary.md")
def test_the_papers_table2_is_transcribed_from_the_supplement():
    import re
    from imitation.learning.comparison import MODEL_ORDER, PAPER_TABLE2, paper_figure
    text = (SHARED / "paper" / "mcp_supplementary.md").read_text()
    names = {"Biped": "biped", "Humanoid": "humanoid", "T-Rex": "trex", "Ant": "ant"}
    found = 0
    for line in text.splitlines():
        m = re.match(r"(Heading|Carry|Dribble|Holdout): (Biped|Humanoid|T-Rex|Ant)\t(.*)", line)
        if not m:
            continue
        row = (m.group(1).lower(), names[m.group(2)])
        cells = re.sub(r"</?b>", "", m.group(3)).split("\t")
        assert len(cells) == len(MODEL_ORDER), line
        for model, cell in zip(MODEL_ORDER, cells):
            expected = None if cell.strip() in ("—", "-") else tuple(float(x) for x in cell.split("±"))
            assert paper_figure(row, model) == expected, (row, model)
        found += 1
    assert found == len(PAPER_TABLE2) == 8
