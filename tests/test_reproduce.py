"""lccfw reproduce: a real (tiny) reproduction on MuJoCo, its report, and each claim's criterion on known data."""

import base64
import json
import re
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from lccfw.cli import app
from lccfw.core.datafile import read_npz
from lccfw.core.exceptions import RenderError
from lccfw.study import figures
from lccfw.study.claims import (
    C3_MIN_OFF_DIAGONAL,
    C4_BAND,
    CLAIMS,
    PAPER_W,
    Outcome,
    RunEvidence,
    Trace,
    band_edge,
    overshoot,
    steady_state_error,
    time_beyond,
    verdict,
)
from lccfw.study.evidence import best_run
from lccfw.study.report import write_report

runner = CliRunner()

#: 2 seeds of 0.3 s episodes, one iteration per stage: a run is 14 episodes
TINY = [
    "--seeds",
    "2",
    "--backends",
    "mujoco",
    "--set",
    "task.duration=0.3",
    "--set",
    "protocol.iterations=1",
    "--workers",
    "1",
    "--quiet",
]
CELLS = ["backend.name=mujoco,seed=0", "backend.name=mujoco,seed=1"]
REPORT = ("REPORT.md", "REPORT.html", "report.json")


@pytest.fixture(scope="module")
def repro(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "out"
    res = runner.invoke(app, ["reproduce", "--out", str(out), *TINY])
    assert res.exit_code == 0, res.output
    return out, res


def claim(doc, key):
    return next(c for c in doc["claims"] if c["id"] == key)


# -- the study and its files ----------------------------------------------------------------------
def test_reproduce_runs_every_seed_on_every_engine_evaluates_them_everywhere_and_writes_the_report(repro):
    out, res = repro
    assert sorted(p.name for p in (out / "runs").iterdir()) == CELLS
    for cell in CELLS:
        run = out / "runs" / cell
        assert (run / "result.json").is_file() and not (run / "checkpoint").exists()
        for engine in ("mujoco", "pybullet"):  # every registered engine, the training one included
            ev = run / "evaluations" / engine
            assert json.loads((ev / "result.json").read_text())["trained_on"] == "mujoco"
            assert "end_on_fall = false" in (ev / "config.toml").read_text()  # simulated to the end
    for name in (*REPORT, "summary.md", "study.toml"):
        assert (out / name).is_file(), name
    figures = sorted(p.name for p in (out / "figures").iterdir())
    assert figures == ["fig3_mujoco.png", "fig4.png", "fig5_mujoco.png", "fig6a.png", "fig6b.png"]
    assert all((out / "figures" / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for f in figures)
    lines = res.output.splitlines()
    assert (
        lines[0]
        == f"Reproduction {out}: 2 runs, 2 finished -> {out / 'REPORT.md'}, {out / 'REPORT.html'}, {out / 'report.json'}"
    )
    assert [line.split(" ", 1)[0] for line in lines[1:]] == ["C1", "C2", "C3", "C4", "C5"]
    assert lines[1].endswith(
        ": mujoco: "
        + "{verdict} ({text})".format(**json.loads((out / "report.json").read_text())["claims"][0]["engines"]["mujoco"])
    )


def test_each_claims_verdict_is_the_one_its_criterion_gives_on_the_runs_files(repro):
    out, _ = repro
    doc = json.loads((out / "report.json").read_text())
    assert [c["id"] for c in doc["claims"]] == ["C1", "C2", "C3", "C4", "C5"]
    assert doc["paper_protocol"] is False and doc["overrides"] == ["task.duration=0.3", "protocol.iterations=1"]
    for k, cell in enumerate(CELLS):
        result = json.loads((out / "runs" / cell / "result.json").read_text())
        c1, c2, c3, c4, c5 = (claim(doc, key)["runs"][k] for key in ("C1", "C2", "C3", "C4", "C5"))
        assert c1["cell"] == cell and c1["seed"] == k
        assert c1["holds"] is result["baseline"]["fell"]
        assert c2["holds"] is result["goal_reached"]
        W = np.array(result["W"])
        assert c3["values"]["W"] == result["W"]
        assert c3["holds"] is bool(np.max(np.abs(W - np.diag(np.diag(W)))) >= C3_MIN_OFF_DIAGONAL)
        ev = read_npz((out / "runs" / cell / "evaluations" / "mujoco" / "trajectory.npz").read_bytes())
        before = Trace(ev["baseline/time"], ev["baseline/theta"][:, 0], False)
        after = Trace(ev["final/time"], ev["final/theta"][:, 0], False)
        band = C4_BAND * abs(0.4 - before.theta[0])
        assert before.time[-1] == pytest.approx(0.288)  # the whole (tiny) episode
        assert c4["values"]["time_beyond_before_s"] == time_beyond(before, 0.4, band)
        assert c4["values"]["time_beyond_after_s"] == time_beyond(after, 0.4, band)
        run = read_npz((out / "runs" / cell / "trajectory.npz").read_bytes())
        back = Trace(run["stage1_back_roll/time"], run["stage1_back_roll/theta"][:, 0], False)
        assert c5["values"]["back_roll"]["overshoot"] == overshoot(back, 0.4)
        assert c5["values"]["back_roll"]["learned_gains"] == result["layer1_params"]["back_roll"]
    for c in doc["claims"]:
        runs = c["runs"]
        k = sum(r["holds"] is True for r in runs)
        assert c["engines"]["mujoco"]["holds"] == k and c["engines"]["mujoco"]["measured"] == 2
    transfer = {(t["trained_on"], t["evaluated_on"]): t for t in doc["transfer"]}
    assert set(transfer) == {("mujoco", "mujoco"), ("mujoco", "pybullet")} and transfer["mujoco", "pybullet"]["n"] == 2


def test_the_report_prints_each_criterion_once_and_embeds_every_figure(repro):
    out, _ = repro
    md = (out / "REPORT.md").read_text()
    for c in CLAIMS:
        assert md.count(c.criterion) == 1, c.id
        assert f"## {c.id}: {c.title}" in md
    assert (
        "**This is not the paper's protocol.** Every run's config was changed with: `task.duration=0.3`, `protocol.iterations=1`."
        in md
    )
    assert "| paper | – | [0.747, 0.110, 0.076] | [0.765, 0.030, 0.000] | [0.183, 0.011, 0.003] |" in md
    linked = re.findall(r"!\[[^\]]*\]\((figures/[^)]+)\)", md)
    assert sorted(linked) == sorted(f"figures/{p.name}" for p in (out / "figures").iterdir())
    page = (out / "REPORT.html").read_text()
    images = re.findall(r'<img alt="[^"]*" src="([^"]+)">', page)
    assert len(images) == len(linked) and all(src.startswith("data:image/png;base64,") for src in images)
    assert base64.b64decode(images[0].split(",", 1)[1]) == (out / linked[0]).read_bytes()
    for c in CLAIMS:
        assert c.title in page


def test_report_rebuilds_the_same_files_from_the_run_directories(repro):
    out, _ = repro
    files = [*REPORT, *(f"figures/{p.name}" for p in (out / "figures").iterdir())]
    before = {name: (out / name).read_bytes() for name in files}
    for name in files:
        (out / name).unlink()
    res = runner.invoke(app, ["reproduce", "--out", str(out), "--report"])
    assert res.exit_code == 0, res.output
    assert {name: (out / name).read_bytes() for name in files} == before


def test_running_it_again_skips_finished_runs_and_runs_only_what_is_missing(repro, tmp_path):
    done, _ = repro
    out = tmp_path / "again"
    shutil.copytree(done, out)
    shutil.rmtree(out / "runs" / CELLS[1])  # seed 1 never ran
    stamps = {p: p.stat().st_mtime_ns for p in (out / "runs" / CELLS[0]).rglob("*.json")}
    res = runner.invoke(app, ["reproduce", "--out", str(out), *TINY])
    assert res.exit_code == 0, res.output
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    for name in ("history.csv", "evaluations/pybullet/result.json"):
        new, old = (d / "runs" / CELLS[1] / name for d in (out, done))
        if name.endswith(".json"):
            drop = ("wall_time_s", "source_run")
            assert {k: v for k, v in json.loads(new.read_text()).items() if k not in drop} == {
                k: v for k, v in json.loads(old.read_text()).items() if k not in drop
            }
        else:
            assert new.read_text() == old.read_text()
    doc = json.loads((out / "report.json").read_text())
    assert [c["engines"] for c in doc["claims"]] == [
        c["engines"] for c in json.loads((done / "report.json").read_text())["claims"]
    ]


def test_without_a_renderer_the_report_says_so_and_draws_the_other_figures(repro, tmp_path, monkeypatch):
    out = tmp_path / "nogl"
    shutil.copytree(repro[0], out)

    def no_renderer(engine, description, *, width, height):
        raise RenderError(f"{engine} cannot render here")

    monkeypatch.setattr(figures, "_open_renderer", no_renderer)
    report = write_report(out)
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["fig4.png", "fig6a.png", "fig6b.png"]
    doc = json.loads((out / "report.json").read_text())
    assert doc["figures"]["fig3_mujoco"] is None and doc["figures"]["fig4"] == "figures/fig4.png"
    md = (out / "REPORT.md").read_text()
    note = (
        f"fig3_mujoco (Fig. 3, mujoco seed {report.runs[report.best['mujoco']].seed}: learned PIDs and W = I (simulated to the end)) "
        "is not drawn: no renderer works here (pybullet: pybullet cannot render here; mujoco: mujoco cannot render here). "
        f"Draw it where one does: lccfw render {out / 'runs' / report.best['mujoco'] / 'evaluations' / 'mujoco'} --episode baseline"
    )
    assert f"- {note}" in md and "fig3_mujoco.png" not in md


# -- bad options: one line, nothing written -------------------------------------------------------
@pytest.mark.parametrize(
    "args, message",
    [
        (["--seeds", "0"], "Error: --seeds must be a whole number of seeds >= 1 (seeds 0 to N-1), got 0"),
        (
            ["--backends", "mujoko"],
            "Error: 'mujoko' is not a registered backend (registered: mujoco, pybullet). Did you mean 'mujoco'?",
        ),
        (
            ["--evaluate-on", "pybulet"],
            "Error: 'pybulet' is not a registered backend (registered: mujoco, pybullet). Did you mean 'pybullet'?",
        ),
        (["--backends", "mujoco,mujoco"], "Error: --backends names 'mujoco' twice"),
        (["--backends", "mujoco,"], "Error: --backends has an empty backend name in 'mujoco,'"),
        (["--set", "seed=3"], "Error: --set seed=3: lccfw reproduce sets seed itself; give --seeds instead"),
        (
            ["--set", "backend.name=mujoco"],
            "Error: --set backend.name=mujoco: lccfw reproduce sets backend.name itself; give --backends instead",
        ),
        (
            ["--set", "execution.workers=2"],
            "Error: --set execution.workers=2: how the runs are executed is given with --workers/--executor/--ray-address",
        ),
        (
            ["--backends", "mujoco", "--set", "task.durration=1"],
            "Error: cell backend.name=mujoco,seed=0: invalid configuration: unknown config key 'task.durration' ([base] of lccfw reproduce) (valid keys here: ",
        ),
        (
            ["--executor", "foo"],
            "Error: invalid execution options: --executor input should be 'serial', 'process' or 'ray', got 'foo'",
        ),
        (
            ["--report", "--seeds", "3"],
            "Error: --report rebuilds the report of the study in --out; --seeds cannot be given with it",
        ),
        (
            ["--report"],
            "Error: --report needs a study directory made by lccfw reproduce (one with study.toml), got --out '{out}'",
        ),
    ],
)
def test_a_bad_option_is_one_error_line_and_writes_nothing(tmp_path, args, message):
    out = tmp_path / "out"
    res = runner.invoke(app, ["reproduce", "--out", str(out), *args])
    assert res.exit_code == 2, res.output
    assert res.output.startswith(message.format(out=out)) and res.output.count("\n") == 1, res.output
    assert not out.exists()


def test_another_reproduction_in_the_same_directory_is_refused_with_the_command_that_continues_it(repro):
    out, _ = repro
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    res = runner.invoke(app, ["reproduce", "--out", str(out), "--seeds", "3", "--backends", "mujoco"])
    assert res.exit_code == 1
    assert res.output == (
        f"Error: --out '{out}' holds another reproduction (2 seeds on mujoco); choose another --out, or continue that one with: "
        f"lccfw reproduce --out {out} --seeds 2 --backends mujoco --evaluate-on pybullet --set task.duration=0.3 --set protocol.iterations=1\n"
    )
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before


def test_report_refuses_a_study_that_reproduce_did_not_make(tmp_path):
    out = tmp_path / "study"
    out.mkdir()
    (out / "study.toml").write_text('[base]\n"backend.name" = "mujoco"\n[grid]\nseed = [0]\n')
    res = runner.invoke(app, ["reproduce", "--out", str(out), "--report"])
    assert res.exit_code == 2
    assert (
        res.output
        == f"Error: --out '{out}' holds a study that lccfw reproduce did not make; rebuild its summary with: lccfw study {out} --summary\n"
    )


def test_the_default_directory_is_reproduce_in_the_current_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["reproduce", "--report"])
    assert (
        res.output
        == "Error: --report needs a study directory made by lccfw reproduce (one with study.toml), got --out 'reproduce'\n"
    )
    import typer

    command = typer.main.get_command(app).commands["reproduce"]
    assert next(p for p in command.params if p.name == "out").help.endswith(
        "(default: ./reproduce, in the current directory)"
    )


# -- the criteria on known data -------------------------------------------------------------------
def trace(theta, dt=0.1, fell=False):
    theta = np.asarray(theta, dtype=float)
    return Trace(np.arange(len(theta)) * dt, theta, fell)


def test_overshoot_steady_state_error_and_time_beyond_on_known_traces():
    up = trace([0.0, 0.2, 0.5, 0.45, 0.41, 0.40, 0.40])
    assert overshoot(up, 0.4) == pytest.approx(0.25)  # 0.1 past a step of 0.4
    assert overshoot(trace([0.0, 0.1, 0.3]), 0.4) == 0.0  # never reached
    assert overshoot(trace([1.0, 0.2, 0.5]), 0.4) == pytest.approx(0.2 / 0.6)  # a step down, 0.2 below
    assert steady_state_error(up, 0.4, 0.2) == pytest.approx(abs(np.mean([0.41, 0.40, 0.40]) - 0.4) / 0.4)
    # beyond 0.42: the samples at 0.5 and 0.45 start two intervals of 0.1 s
    assert time_beyond(up, 0.4, 0.02) == pytest.approx(0.2)
    assert time_beyond(trace([1.0, 0.2, 0.3, 0.4]), 0.4, 0.02) == pytest.approx(
        0.2
    )  # below a set point reached from above


def evidence(*, fell=True, goal=False, W=None, before=None, after=None, back=None, hip=None, hold=None):
    result = {
        "baseline": {
            "fell": fell,
            "time_on_ground_s": 10.5 if fell else 0.0,
            "ended_at_fall_s": 1.5 if fell else None,
            "one_leg_time_s": 0.0,
        },
        "final": {
            "fell": False,
            "one_leg_time_s": 9.0,
            "final_errors_rad": {"a": 0.01, "b": -0.02, "c": 0.03},
            "cost": 50.0,
            "hold": hold,
        },
        "goal_reached": goal,
        "first_goal_evaluation": 600 if goal else None,
        "evaluations": 700,
        "W": (np.eye(3) if W is None else np.asarray(W)).tolist(),
        "layer1_params": {"back": [0.7, 0.1, 0.07], "hip": [0.7, 0.03, 0.0]},
    }
    stage1 = {k: v for k, v in (("back", back), ("hip", hip)) if v is not None}
    return RunEvidence("cell", "mujoco", 0, result, ("back", "hip", "knee"), (0.4, 1.5, 1.5), stage1, before, after)


def outcome(key, run):
    return next(c for c in CLAIMS if c.id == key).test(run)


def test_c1_holds_when_w_identity_fell_and_c2_when_the_goal_was_reached():
    assert outcome("C1", evidence(fell=True)).holds is True
    assert outcome("C1", evidence(fell=True)).text == "fell (stopped at 1.50 s), 10.50 s on the ground"
    assert outcome("C1", evidence(fell=False)).holds is False
    assert outcome("C2", evidence(goal=True)).holds is True
    held = {"held": True, "held_s": 10.016, "ended_by": None}
    assert outcome("C2", evidence(goal=True, hold=held)).text == (
        "held goal at evaluation 601; 9.00 s on one leg, final errors +0.010 / -0.020 / +0.030 rad, held 10.02 s past T"
    )
    assert outcome("C2", evidence(goal=False)).holds is False
    # a goal at T that did not hold is no goal, and says how long it stood and why it ended
    tipped = outcome("C2", evidence(goal=False, hold={"held": False, "held_s": 1.376, "ended_by": "margin"}))
    assert tipped.holds is False and tipped.values["held_s"] == 1.376
    assert tipped.text == (
        "no held goal in 700 evaluations (did not fall, 9.00 s on one leg, final errors +0.010 / -0.020 / +0.030 rad, "
        "the goal at T held 1.38 s past it (margin))"
    )


def test_c3_needs_an_off_diagonal_term_of_the_stated_size_and_reports_the_papers_signs():
    assert outcome("C3", evidence(W=np.eye(3))).holds is False
    grown = np.eye(3)
    grown[2, 0] = -C3_MIN_OFF_DIAGONAL
    assert outcome("C3", evidence(W=grown)).holds is True
    grown[2, 0] = -0.099
    assert outcome("C3", evidence(W=grown)).holds is False
    paper = np.array(PAPER_W)
    o = outcome("C3", evidence(W=paper * [[1, 1, -1], [1, 1, 1], [1, 1, 1]]))  # W13 of the other sign
    assert (
        o.holds is True
        and o.values["largest_at"] == [1, 2]
        and o.values["largest_off_diagonal"] == pytest.approx(0.364336)
    )
    assert [t["same_sign"] for t in o.values["paper_terms"].values()] == [True, False, True]
    assert (
        o.values["same_sign_off_diagonal"] == 5
        and "signs as the paper's: 2 of 3 of these, 5 of 6 off-diagonal terms" in o.text
    )


def test_c4_holds_when_the_back_spends_less_time_past_its_set_point_after_learning():
    long = trace([0.0, 0.5, 0.5, 0.5, 0.45, 0.4, 0.4])
    short = trace([0.0, 0.5, 0.4, 0.4, 0.4, 0.4, 0.4])
    assert outcome("C4", evidence(before=long, after=short)).holds is True
    assert outcome("C4", evidence(before=short, after=long)).holds is False
    assert outcome("C4", evidence(before=short, after=short)).holds is False  # not shorter
    missing = outcome("C4", evidence(before=None, after=short))
    assert missing.holds is None and missing.text == "no evaluation on mujoco with the episodes simulated to their end"
    # a step down (a negative set point): the band's edge is below the set point, in the text too
    down = RunEvidence(
        "cell",
        "mujoco",
        0,
        evidence().result,
        ("back", "hip", "knee"),
        (-0.4, 1.5, 1.5),
        {},
        trace([0.0, -0.5, -0.5, -0.4, -0.4]),
        trace([0.0, -0.4, -0.4, -0.4, -0.4]),
    )
    o = outcome("C4", down)
    assert o.holds is True and "beyond -0.420 rad" in o.text
    assert band_edge(trace([0.0, -0.4]), -0.4, 0.02) == pytest.approx(-0.42) and band_edge(
        trace([0.0, 0.4]), 0.4, 0.02
    ) == pytest.approx(0.42)


def test_c5_asks_a_large_back_overshoot_without_steady_error_or_fall_and_a_hip_that_tracks():
    steady = [0.4] * 12  # the last second at the set point (dt 0.1 s)
    back = trace([0.0, 0.3, 0.5, *steady])  # 25 % overshoot
    hip = trace([0.0, 1.0, 1.55, *[1.5] * 12])  # 3.3 %
    assert outcome("C5", evidence(back=back, hip=hip)).holds is True
    assert outcome("C5", evidence(back=trace([0.0, 0.3, 0.46, *steady]), hip=hip)).holds is False  # 15 %: not large
    assert outcome("C5", evidence(back=trace([0.0, 0.3, 0.5, *steady], fell=True), hip=hip)).holds is False
    assert (
        outcome("C5", evidence(back=trace([0.0, 0.3, 0.5, *[0.43] * 12]), hip=hip)).holds is False
    )  # 7.5 % steady error
    assert outcome("C5", evidence(back=back, hip=trace([0.0, 1.0, 1.7, *[1.5] * 12]))).holds is False  # hip 13 %
    o = outcome("C5", evidence(back=None, hip=hip))
    assert o.holds is None and o.text == "no stage-1 episode of back (stage 1 not run)"
    one = RunEvidence("cell", "mujoco", 0, evidence().result, ("back",), (0.4,), {"back": back}, None, None)
    o = outcome("C5", one)
    assert o.holds is None and o.text == "needs the back and the hip as the first two task joints (the task has back)"


def test_a_verdict_counts_the_seeds_where_a_claim_holds():
    yes, no, unknown = Outcome(True, "", {}), Outcome(False, "", {}), Outcome(None, "", {})
    assert verdict([yes, yes]) == {
        "verdict": "holds",
        "holds": 2,
        "measured": 2,
        "runs": 2,
        "text": "holds in 2 of 2 seeds",
    }
    assert verdict([no])["verdict"] == "does not hold" and verdict([no])["text"] == "holds in 0 of 1 seed"
    assert verdict([yes, no, None, unknown]) == {
        "verdict": "holds in some seeds",
        "holds": 1,
        "measured": 2,
        "runs": 4,
        "text": "holds in 1 of 2 seeds (2 not measured)",
    }
    assert verdict([None])["verdict"] == "not measured"


def test_the_best_run_is_the_cheapest_that_reached_the_goal_else_the_cheapest():
    def run(seed, cost, goal):
        e = evidence(goal=goal)
        e.result["final"]["cost"] = cost
        return RunEvidence(f"s{seed}", "mujoco", seed, e.result, e.joints, e.setpoints)

    assert best_run([run(0, 10.0, False), run(1, 50.0, True), run(2, 40.0, True)]).seed == 2
    assert best_run([run(0, 10.0, False), run(1, 5.0, False)]).seed == 1
    assert best_run([]) is None


def test_the_docs_quote_every_criterion_as_the_code_states_it():
    from pathlib import Path

    page = " ".join((Path(__file__).resolve().parents[1] / "docs" / "reproduce.md").read_text().split())
    for c in CLAIMS:
        assert c.criterion in page, c.id


def test_a_failed_run_is_in_the_report_and_the_exit_code_is_1(repro, tmp_path):
    out = tmp_path / "failed"
    shutil.copytree(repro[0], out)
    run = out / "runs" / CELLS[1]
    (run / "result.json").unlink()
    shutil.rmtree(run / "evaluations")
    (run / "checkpoint").mkdir()
    (run / "checkpoint" / "state.json").write_text("{}")  # interrupted, and its checkpoint damaged since
    res = runner.invoke(app, ["reproduce", "--out", str(out), *TINY])
    assert res.exit_code == 1, res.output
    again = (
        f"lccfw reproduce --out {out} --seeds 2 --backends mujoco --set task.duration=0.3 --set protocol.iterations=1"
    )
    assert (
        res.output.splitlines()[-1]
        == f"Error: 1 cell failed (see error in {out / 'REPORT.md'}); re-run `{again}` to try them again"
    )
    doc = json.loads((out / "report.json").read_text())
    c1 = claim(doc, "C1")
    assert c1["runs"][1]["status"] == "failed" and c1["runs"][1]["holds"] is None
    assert c1["engines"]["mujoco"]["measured"] == 1 and c1["engines"]["mujoco"]["text"].endswith(
        "of 1 seed (1 not measured)"
    )
    assert "| mujoco | 1 | run failed: learning: " in (out / "REPORT.md").read_text()
