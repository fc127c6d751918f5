"""The README's install and test commands are exactly the ones CI runs, and the numbers the README and docs/ quote
are the committed files' that produced them."""

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _ci_command(marker: str) -> str:
    lines = (ROOT / ".ci" / "run").read_text().splitlines()
    return lines[lines.index(f"# README: {marker}") + 1].strip()


def test_ci_runs_the_readme_commands():
    readme = (ROOT / "README.md").read_text()
    for marker in ("install", "test"):
        assert f"```sh\n{_ci_command(marker)}\n```" in readme


def test_readme_names_the_main_job():
    assert "```sh\ntreegen pipeline --out out\n```" in (ROOT / "README.md").read_text()


def test_the_plants_paragraph_is_the_committed_grid():
    """Each "NAME tree against teacher (L leaves" in the README's plants paragraph is that row of plants.json."""
    import json
    import re
    readme = (ROOT / "README.md").read_text()
    para = " ".join(readme[readme.index("- **Results across plants**"):
                           readme.index("- **Certificates on the analytic plants**")].split())
    rows = json.loads((ROOT / "docs" / "results-plants" / "plants.json").read_text())["rows"]

    def row(name):
        return next(r for r in rows if r["plant"].startswith(name + "-"))

    claims = re.findall(r"(\w+) (-?[0-9.]+) against (-?[0-9.]+) \(([0-9]+) leaves", para)
    assert len(claims) == 7
    for name, tree, teacher, leaves in claims:
        r = row(name)
        assert (f"{r['tree']['mean_return']:.1f}", f"{r['teacher']['mean_return']:.1f}", r["tree"]["leaves"]) == \
            (tree, teacher, int(leaves)), name
    r = row("Pendulum")
    assert f"Pendulum's {r['tree']['leaves']}-leaf tree returns {r['tree']['mean_return']:.1f} against " \
           f"{r['teacher']['mean_return']:.1f}" in para


def _teacher_json(plant_id):
    return json.loads((ROOT / "treegen" / "data" / "teachers" / plant_id / "teacher.json").read_text())


def _same(quoted: str, value: float) -> bool:
    """A number as the docs print it: `value` rounded to as many decimals as `quoted` shows."""
    return quoted == f"{value:.{len(quoted.split('.')[1]) if '.' in quoted else 0}f}"


def _table_rows(text: str, header: str, after: str) -> list[list[str]]:
    """The cells of the markdown table that starts at `header`, up to `after`."""
    table = text[text.index(header):text.index(after)]
    return [[c.strip() for c in line.strip("|").split("|")] for line in table.splitlines()[2:] if line.strip()]


def test_the_plants_table_is_the_registry_and_the_shipped_teachers():
    """Each row of the README's plants table: the plant's observation and action sizes, and the mean, min and
    threshold it quotes for the shipped teacher, as the registry and that teacher's teacher.json hold them."""

    from treegen import plants
    readme = (ROOT / "README.md").read_text()
    rows = _table_rows(readme, "| plant | observation | action |", "Every teacher's 100 evaluation")
    assert len(rows) == sum(p.source == "builtin" for p in plants.registered())  # other tests register their own
    for name, obs, action, teacher in rows:
        plant = plants.get(name.split()[0])
        space = plant.action
        size = len(space.labels) if space.kind == "discrete" else len(space.names)
        assert (int(obs), action) == (len(plant.observation), f"{space.kind.capitalize()} {size}"), name
        if plant.id == "InvertedPendulum-v5":
            continue
        ev = _teacher_json(plant.id)["evaluation"]
        for key in ("mean", "min"):
            quoted = re.search(rf"\b{key} (-?[0-9.]+)", teacher)
            if quoted:
                text = quoted.group(1).rstrip(".")
                assert _same(text, ev[key + "_return"]), (name, key)
        assert ("**not solved** (" in teacher) == (ev["threshold_met"] is False), name
        if ev["threshold_met"] is False:
            assert re.search(r"\*\*not solved\*\* \(([0-9.]+)", teacher).group(1) == f"{ev['reward_threshold']:g}"
        if "`kind: tree`" in teacher:  # an oracle's law file: its size as the row states it
            from treegen import tree as tree_mod
            law = tree_mod.load(ROOT / "treegen" / "data" / "teachers" / plant.id / "law.json")
            words = {"one": 1, "two": 2}
            size = re.search(r"`kind: tree`, (\w+) (nodes|split|affine leaf|constant leaves)", teacher)
            count, what = words.get(size.group(1)) or int(size.group(1)), size.group(2)
            assert count == {"nodes": len(law.nodes), "split": len(law.nodes) - len(law.leaves),
                             "affine leaf": len(law.leaves), "constant leaves": len(law.leaves)}[what], name
            assert what != "affine leaf" or all(nd.is_affine for nd in law.leaves), name
            assert what != "constant leaves" or not any(nd.is_affine for nd in law.leaves), name


def test_the_teachers_table_is_each_teacher_json():
    """docs/TEACHERS.md's table: steps, seed, wall time, mean / min and the threshold of each shipped teacher."""
    text = (ROOT / "docs" / "TEACHERS.md").read_text()
    rows = _table_rows(text, "| plant | teacher | steps |", "Rerun an oracle with")
    assert len(rows) == 8
    for plant_id, _, steps, seed, wall, returns, solved in rows:
        meta = _teacher_json(plant_id)
        ev = meta["evaluation"]
        seconds = meta.get("train_seconds")
        mean, low = returns.split(" / ")
        assert (int(steps), seed, wall) == (meta["steps"], "-" if meta["seed"] is None else str(meta["seed"]),
                                            "-" if seconds is None else f"{int(seconds + 0.5)} s"), plant_id
        assert _same(mean, ev["mean_return"]) and _same(low, ev["min_return"]), plant_id
        threshold = ev["reward_threshold"]
        assert solved == ("(none)" if threshold is None else
                          f"{'yes' if ev['threshold_met'] else 'no'} ({threshold:g})"), plant_id


def test_the_export_size_table_is_the_round1_trees_c_today(tmp_path):
    """The README's m2cgen table: treegen's C for tests/data/round1_tree.json, at each comments level, in bytes
    and as a ratio to m2cgen's row."""

    from treegen.export import export
    readme = (ROOT / "README.md").read_text()
    m2cgen = int(re.search(r"\| m2cgen 0\.10 `export_to_c` \| ([\d,]+) B \|", readme).group(1).replace(",", ""))
    for level, label in (("minimal", r"treegen, default \(`--comments minimal`\)"),
                         ("rules", r"treegen `--comments rules` \(the old default, re-indented\)")):
        size, ratio = re.search(rf"\| {label} \| ([\d,]+) B \(([\d.]+)x\) \|", readme).groups()
        source = next(p for p in export(ROOT / "tests" / "data" / "round1_tree.json", "c", tmp_path / level,
                                        comments=level) if p.suffix == ".c")
        assert int(size.replace(",", "")) == source.stat().st_size, level
        assert ratio == f"{source.stat().st_size / m2cgen:.2f}", level


def test_the_evaluate_table_rows_are_the_trees_metrics():
    """The README's evaluate table: the default tree's row is generated/metrics.json (the run that wrote the tree),
    the round-1 row the metrics its tree file carries (tests/data/round1_tree.json)."""
    readme = (ROOT / "README.md").read_text()
    for label, metrics in (
            ("default tree (from LQR)", json.loads((ROOT / "generated" / "metrics.json").read_text())["tree"]),
            ("round-1 default (from TD3, 128 constant leaves)",
             json.loads((ROOT / "tests" / "data" / "round1_tree.json").read_text())["provenance"]["metrics"])):
        row = next(line for line in readme.splitlines() if line.startswith(f"| {label} |"))
        success, ret, theta, x, switches, depth, leaves = [c.strip() for c in row.strip("|").split("|")][1:]
        raw, deadband = re.fullmatch(r"([\d.]+) \(([\d.]+)\)", switches).groups()
        assert success == f"{metrics['success_rate']:.0%}" and ret == f"{metrics['mean_return']:g}", label
        assert _same(theta, metrics["max_abs_theta"]) and _same(x, metrics["max_abs_x"]), label
        assert _same(raw, metrics["sign_switches_per_s"]), label
        assert _same(deadband, metrics["sign_switches_per_s_deadband"]), label
        assert (int(depth), int(leaves)) == (metrics["depth"], metrics["leaves"]), label


def test_the_shipped_teacher_paragraph_is_its_teacher_json():
    """"solved InvertedPendulum-v5 at N steps in S s of one CPU core (W of them random warm-up" and the folder's
    size, as treegen/data/teacher holds them."""
    readme = (ROOT / "README.md").read_text()
    folder = ROOT / "treegen" / "data" / "teacher"
    meta = json.loads((folder / "teacher.json").read_text())
    steps, seconds, warmup = re.search(r"solved InvertedPendulum-v5 at ([\d,]+) steps in (\d+) s of one CPU core "
                                       r"\(([\d,]+) of them random warm-up", readme).groups()
    assert meta["solved"] and int(steps.replace(",", "")) == meta["steps"]
    assert int(seconds) == round(meta["train_seconds"])
    assert int(warmup.replace(",", "")) == meta["config"]["learning_starts"]
    kb = int(re.search(r"`treegen/data/teacher/` \((\d+) KB", readme).group(1))
    assert kb == round(sum(p.stat().st_size for p in folder.iterdir()) / 1000, -1)


def test_the_learned_teacher_page_is_its_teacher_json():
    """docs/LEARNED_TEACHER.md's training command, steps, times and gains are the ARS teacher.json's."""
    text = (ROOT / "docs" / "LEARNED_TEACHER.md").read_text()
    meta = _teacher_json("InvertedPendulum-v5-ars")
    block = text[text.index("```sh\n") + 6:text.index("treegen pipeline --oracle ars --out out/ars")]
    command, comment = block.split("#", 1)
    assert " ".join(command.replace("\\\n", " ").split()[4:]) == meta["command"]  # after OMP_NUM_THREADS=1 nice -n 5
    steps, wall, cpu = re.search(r"([\d,]+) steps, (\d+) s wall, (\d+) s CPU", comment).groups()
    assert (int(steps.replace(",", "")), int(wall), int(cpu)) == \
        (meta["steps"], round(meta["train_seconds"]), round(meta["train_cpu_seconds"]))
    row = next(line for line in text.splitlines() if line.startswith("| ARS teacher ("))
    gains = row.split("|")[2].split(",")
    assert len(gains) == 4 and all(_same(g.strip(), k) for g, k in zip(gains, meta["gains"]))


def test_the_plants_page_quotes_treegen_plants():
    """docs/PLANTS.md's `treegen plants` transcript: each line that names one plant is that plant's summary (with
    "..." standing for a run of its observation names)."""

    from treegen import plants
    text = (ROOT / "docs" / "PLANTS.md").read_text()
    block = text[text.index("$ treegen plants"):].split("```")[0].splitlines()[1:]
    quoted = [line for line in block if re.match(r"[\w-]+: obs \d+", line)]
    assert len(quoted) >= 4
    for line in quoted:
        summary = plants.get(line.split(":")[0]).summary()
        head, _, tail = line.partition("...")
        assert summary == line if not tail else (summary.startswith(head) and summary.endswith(tail)), line


def test_the_default_trees_oracle_is_the_one_quoted():
    """The README's Q and R and docs/RESULTS.md's oracle hash are those generated/tree.json was distilled from."""
    teacher = json.loads((ROOT / "generated" / "tree.json").read_text())["provenance"]["teacher"]
    q = ", ".join(f"{v:g}" for v in teacher["config"]["q"])
    assert f"oracle (Q = diag({q}), R = {teacher['config']['r']:g}," in (ROOT / "README.md").read_text()
    quoted = re.search(r"all three kernels give oracle `([0-9a-f]+)\.\.\.`", (ROOT / "docs" / "RESULTS.md").read_text())
    assert teacher["sha256"].startswith(quoted.group(1)) and len(quoted.group(1)) >= 8
