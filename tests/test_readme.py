import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
GUIDE = README.parent / "docs" / "guide.md"


def test_readme_starts_with_the_two_commands():
    lines = README.read_text().splitlines()
    block = lines[lines.index("```bash") + 1 : lines.index("```bash") + 3]
    assert block == [
        'pip install -e ".[dev]" && python recipes/gridworld.py',
        'pip install -e ".[dev]" && python -m pytest -q',
    ]
    ci = (README.parent / ".ci" / "run").read_text()
    assert block[1] in ci


def test_the_readme_is_short():
    # two generated result blocks (on- and off-policy) and the rest by hand
    assert len(README.read_text().splitlines()) <= 165


def test_the_guide_composition_example_runs(capsys):
    code = re.findall(r"```python\n(.*?)```", GUIDE.read_text(), re.S)[0]
    exec(compile(code, str(GUIDE), "exec"), {})
    gaps = capsys.readouterr().out
    # sMDPO from the uniform policy (every seed the same start): a gap of −0.0085 per seed after 1500 iterations
    # (a little above the optimum, as the constraint is still a little violated: docs/algorithms.md §sMDPO)
    assert gaps.strip() == "tensor([-0.0085, -0.0085, -0.0085, -0.0085, -0.0085], dtype=torch.float64)"


def test_readme_neural_snippet_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    snippet = next(b for b in blocks if "ClipPPOLoss" in b)
    exec(compile(snippet, str(README), "exec"), {})
    assert capsys.readouterr().out.strip().splitlines()[-1] == "λ = tensor([0.0000, 0.3813])"  # seeded torch and env


def test_the_guide_bring_your_own_env_example_prints_its_numbers(capsys):
    blocks = re.findall(r"```python\n(.*?)```", GUIDE.read_text(), re.S)
    snippet = next(b for b in blocks if "make_gym_cmdp" in b)
    exec(compile(snippet, str(GUIDE), "exec"), {})
    out = capsys.readouterr().out.splitlines()
    assert out == ["episode cost per env: [0.0, 44.0, 85.0, 77.0]", "equals the steps spinning beyond 4 rad/s: True"]


def test_readme_velocity_block_is_the_tables_halfcheetah_rows():
    """The README shows the safe-locomotion table's HalfCheetah rows as ``bench_safe_velocity.py --report`` wrote
    them; the other tasks are behind the link."""
    block = README.read_text().split("<!-- velocity-results -->\n")[1].split("<!-- /velocity-results -->")[0]
    table = (README.parent / "benchmarks" / "results" / "safe_velocity.md").read_text()
    rows = [line for line in block.splitlines() if line.startswith("| ") and not line.startswith("| task")]
    assert rows and all(line.startswith("| halfcheetah_velocity |") for line in rows)
    assert rows == [line for line in table.splitlines() if line.startswith("| halfcheetah_velocity |")]
    assert "benchmarks/results/safe_velocity.md" in README.read_text()


def test_readme_off_policy_block_is_the_tables_finished_rows_at_a_million_steps():
    """The README shows the off-policy table's finished 10⁶-step rows at one gradient step per collected step as
    ``bench_off_policy.py --report`` wrote them, under the table's own header; the other cells are behind the link."""
    block = README.read_text().split("<!-- off-policy-results -->\n")[1].split("<!-- /off-policy-results -->")[0]
    report = (README.parent / "benchmarks" / "results" / "off_policy.md").read_text()
    table = report.split("## Against the targets")[0].splitlines()  # the cells' table, not the verdicts under it
    lines = block.splitlines()
    assert lines[:2] == [line for line in table if line.startswith(("| task", "|---"))]
    expected = [line for line in table if " | 1,000,000 | " in line and "(running)" not in line and "_utd" not in line]
    tasks = {"| halfcheetah_velocity", "| walker2d_velocity", "| ant_velocity", "| hopper_velocity"}
    assert {line.split(" | ")[0] for line in expected} == tasks and lines[2:] == expected  # every task, as reported
    assert "benchmarks/results/off_policy.md" in README.read_text()


def test_the_algorithm_table_is_the_registry():
    """Each row: the name, its neural preset's primal loss, actor optimizer and dual rule, and its policy kinds, as
    the registry has them (a new entry or a changed preset that the README does not show fails here)."""
    from torchrl_cmdp.algorithms import ALGORITHMS
    from torchrl_cmdp.algorithms.base import KINDS

    block = README.read_text().split("<!-- algorithm-table -->\n")[1].split("<!-- /algorithm-table -->")[0]
    rows = [[c.strip().strip("`") for c in line.strip("|").split("|")] for line in block.splitlines()[2:]]
    shown = {r[0]: r[1:5] for r in rows}
    expected = {}
    for name, algorithm in ALGORITHMS.items():
        preset = algorithm.defaults("neural")
        kinds = ", ".join(k for k in KINDS if getattr(algorithm, k) is not None)
        expected[name] = [preset["primal"]["loss"], preset["actor_optimizer"]["name"], preset["dual"]["rule"], kinds]
    assert shown == expected


def test_the_lifecycle_snippet_runs_on_a_trained_run(tmp_path, capsys):
    from safe_control import experiment

    from tests.conftest import compose_recipe

    run = tmp_path / "run"
    small = ("seeds=[1,2]", "env.envs_per_seed=2", "env.steps_per_env=50", "algorithm.minibatch_size=50",
             "iterations=1", "eval_every=0", "progress=false", "figure=false")  # fmt: skip
    experiment(compose_recipe("safe_control", *small), run)
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    snippet = next(b for b in blocks if "load_policy" in b).replace("runs/cheetah", str(run))
    exec(compile(snippet, str(README), "exec"), {})
    assert capsys.readouterr().out.strip() == "torch.Size([4])"  # CartPole: an action index per env


def test_the_tutorials_run(capsys):
    tutorials = README.parent / "docs" / "tutorials.md"
    for block in re.findall(r"```python\n(.*?)```", tutorials.read_text(), re.S):
        exec(compile(block, str(tutorials), "exec"), {})
    assert capsys.readouterr().out.strip().splitlines() == [
        "episodes ended: 0 | λ in [0, 100]: True",
        "gda λ finite and in [0, 100]: True",
        "cbp λ finite and in [0, 100]: True",
    ]
