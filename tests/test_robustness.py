"""lccfw robustness: the perturbations each backend applies, the controller wrapper, the command."""

import csv
import io
import json

import numpy as np
import pytest
from helpers import claimed_output, doc_quote, drive
from typer.testing import CliRunner

import lccfw
from lccfw.cli import app
from lccfw.controllers.base import Controller
from lccfw.controllers.linear import LinearLayer
from lccfw.core.exceptions import InvalidConfig
from lccfw.core.plugins import get_registry
from lccfw.sim.perturbations import RobustnessOptions, draw_conditions
from lccfw.sim.robot import Push, Robot
from lccfw.task.perturbed import PerturbedController

TASK_JOINTS = ["back_roll", "left_hip_pitch", "left_knee_pitch"]
BACKENDS = get_registry().names("backend")
runner = CliRunner()


@pytest.fixture(params=BACKENDS)
def make_robot(request, description):
    cls = get_registry().load("backend", request.param)
    made = []

    def make():
        made.append(cls(description, physics_dt=0.004, control_dt=0.032))
        return made[-1]

    yield make
    for r in made:
        r.close()


# -- the backends -------------------------------------------------------------------------------
def test_every_builtin_backend_supports_mass_friction_and_push():
    for name in BACKENDS:
        assert get_registry().load("backend", name).perturbations == {"mass", "friction", "push"}


def test_a_mass_scaled_link_reports_the_scaled_mass_and_perturb_restores_it(make_robot, standing):
    robot = make_robot()
    robot.reset(standing, velocity_joints=[])
    names, nominal, _ = robot.link_world_coms()
    robot.perturb(mass_scale={"torso": 1.1, "left_foot": 0.9})
    robot.reset(standing, velocity_joints=[])
    _, scaled, _ = robot.link_world_coms()
    expected = nominal.copy()
    expected[names.index("torso")] *= 1.1
    expected[names.index("left_foot")] *= 0.9
    np.testing.assert_allclose(scaled, expected, rtol=1e-12)
    assert scaled[names.index("torso")] != nominal[names.index("torso")]
    robot.perturb()
    robot.reset(standing, velocity_joints=[])
    assert np.array_equal(robot.link_world_coms()[1], nominal)


def test_friction_scale_changes_the_feet_coefficient_only(make_robot, standing, description):
    robot = make_robot()
    robot.reset(standing, velocity_joints=[])
    nominal = robot.contact_settings()
    robot.perturb(friction_scale=0.8)
    robot.reset(standing, velocity_joints=[])
    scaled = robot.contact_settings()
    for link, mu in nominal.items():
        if link in description.feet:
            assert scaled[link] == pytest.approx(0.8 * mu, rel=1e-6)
        else:
            assert scaled[link] == mu
    robot.perturb()
    robot.reset(standing, velocity_joints=[])
    assert robot.contact_settings() == nominal


def test_a_push_moves_the_base_inside_its_window_only(make_robot, standing):
    robot = make_robot()

    def base_x(push):
        robot.perturb(push=push)
        rows = drive(robot, standing, [], [[]] * 8)
        return rows[:, -7]  # base x

    still = base_x(None)
    pushed = base_x(Push("torso", (80.0, 0.0, 0.0), 0.064, 0.1))
    later = base_x(Push("torso", (80.0, 0.0, 0.0), 5.0, 0.1))  # after the 8 steps driven
    assert np.array_equal(pushed[:2], still[:2])  # nothing before the window starts (t = 0.064 s)
    assert pushed[-1] - still[-1] > 0.003  # pushed forward (+x) by millimetres
    assert np.array_equal(later, still)


def test_a_nominal_episode_after_perturbed_ones_is_bit_identical_to_a_fresh_robots(make_robot, standing):
    commands = np.random.default_rng(1).normal(0, 1.0, size=(15, 3))
    fresh = drive(make_robot(), standing, TASK_JOINTS, commands)
    robot = make_robot()
    names = list(robot.description.links)
    robot.perturb(
        mass_scale={n: 1.0 + 0.05 * (k % 3 - 1) for k, n in enumerate(names)},
        friction_scale=1.2,
        push=Push("torso", (0.0, 40.0, 0.0), 0.0, 0.1),
    )
    perturbed = drive(robot, standing, TASK_JOINTS, commands)
    robot.perturb()
    again = drive(robot, standing, TASK_JOINTS, commands)
    assert not np.array_equal(perturbed, fresh)
    assert np.array_equal(again, fresh)


def test_perturb_rejects_an_unknown_link(make_robot):
    from lccfw.core.exceptions import SimulationError

    robot = make_robot()
    with pytest.raises(SimulationError, match="mass_scale names 'tail', which is not a link of robot 'humanoid25'"):
        robot.perturb(mass_scale={"tail": 1.1})


def test_the_default_perturb_refuses_what_the_backend_does_not_list(description):
    class Plain(Robot):
        backend_name = "plain"
        perturbations = frozenset({"push"})
        reset = apply = step = observe = close = lambda self, *a, **k: None

    robot = Plain(description, physics_dt=0.004, control_dt=0.032)
    robot.perturb(push=Push("torso", (1.0, 0.0, 0.0), 0.0, 0.1))  # listed: the default accepts it
    robot.perturb()
    with pytest.raises(InvalidConfig) as err:
        robot.perturb(mass_scale={"torso": 1.1})
    assert str(err.value).startswith("backend 'plain' does not support --mass (its perturbations: push;")
    with pytest.raises(InvalidConfig, match="backend 'plain' does not support --friction"):
        robot.perturb(friction_scale=0.9)


# -- the controller wrapper and the draws ----------------------------------------------------------
def _linear(n=2):
    layer = LinearLayer(n)
    return Controller([layer])


def test_a_delayed_controller_applies_each_command_k_calls_late():
    c = PerturbedController(_linear(), delay=2)
    out = [c(np.array([k, -k], dtype=float)) for k in range(1, 5)]
    assert [o.tolist() for o in out] == [[0, 0], [0, 0], [1, -1], [2, -2]]
    c.reset()
    assert c(np.array([7.0, 7.0])).tolist() == [0, 0]


def test_sensor_noise_is_seeded_per_episode_and_zero_noise_is_exact():
    c = PerturbedController(_linear(), noise_std=0.01, seed=5)
    first = [c(np.zeros(2)) for _ in range(3)]
    c.reset()
    again = [c(np.zeros(2)) for _ in range(3)]
    assert np.array_equal(first, again) and 0 < np.abs(first).max() < 0.05
    other = PerturbedController(_linear(), noise_std=0.01, seed=6)
    assert not np.array_equal(first[0], other(np.zeros(2)))
    exact = PerturbedController(_linear(), noise_std=0.0, delay=0)
    assert exact(np.array([0.3, -0.2])).tolist() == [0.3, -0.2]


def test_conditions_start_nominal_stay_in_range_and_each_kind_has_its_own_stream(description):
    kw = dict(links=description.links, joints=description.joint_names, duration=12.0)
    a = draw_conditions(RobustnessOptions(samples=5, seed=3, mass=0.1), **kw)
    b = draw_conditions(RobustnessOptions(samples=5, seed=3, mass=0.1, friction=0.2, push=50.0), **kw)
    assert a[0].nominal and b[0].nominal and not a[1].nominal
    assert [c.mass_scale for c in a] == [c.mass_scale for c in b]  # friction and push leave the mass draws alone
    factors = np.array([f for c in a[1:] for _, f in c.mass_scale])
    assert len(a[1].mass_scale) == len(description.links) and np.all(np.abs(factors - 1) <= 0.1)
    assert all(0.8 <= c.friction_scale <= 1.2 and c.push.link == "torso" and 0 <= c.push.start_s <= 11.9 for c in b[1:])
    assert all(np.hypot(*c.push.force[:2]) == pytest.approx(50.0) and c.push.force[2] == 0 for c in b[1:])
    assert draw_conditions(RobustnessOptions(samples=5, seed=3, mass=0.1), **kw) == a
    assert draw_conditions(RobustnessOptions(samples=5, seed=4, mass=0.1), **kw) != a


# -- the command ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("rob") / "run"
    res = runner.invoke(
        app,
        [
            "run",
            "--backend",
            "mujoco",
            "--iterations",
            "1",
            "--workers",
            "1",
            "--set",
            "task.duration=0.96",
            "--out",
            str(out),
            "--quiet",
        ],
    )
    assert res.exit_code == 0, res.output
    return out


ALL = [
    "--mass",
    "0.1",
    "--friction",
    "0.1",
    "--joint-noise",
    "0.01",
    "--delay",
    "1",
    "--sensor-noise",
    "0.005",
    "--push",
    "30",
]


def _robustness(run_dir, *args):
    res = runner.invoke(app, ["robustness", str(run_dir), "--quiet", *args])
    assert res.exit_code == 0, res.output
    return res


def test_robustness_writes_its_files_and_sample_0_is_the_runs_own_episode(run_dir):
    res = _robustness(run_dir, "--backend", "mujoco", "--samples", "3", "--workers", "1", "--name", "a", *ALL)
    out = run_dir / "robustness" / "a"
    assert sorted(p.name for p in out.iterdir()) == ["robustness.json", "robustness.png", "samples.csv", "timing.json"]
    doc = json.loads((out / "robustness.json").read_text())
    src = json.loads((run_dir / "result.json").read_text())
    section = doc["backends"]["mujoco"]
    assert doc["trained_on"] == "mujoco" and section["samples"] == 3 and len(section["results"]) == 3
    first = section["results"][0]
    assert first["perturbation"]["nominal"] and first["learned"]["cost"] == src["final"]["cost"]
    assert first["identity"]["cost"] == src["baseline"]["cost"]
    assert first["learned"]["goal_reached"] == src["final"]["goal_reached"]
    later = section["results"][1]["perturbation"]
    assert not later["nominal"] and later["delay_steps"] == 1 and later["push"]["duration_s"] == 0.1
    assert len(later["mass_scale"]) == 26 and len(later["joint_noise_rad"]) == 25
    for name in ("learned", "identity"):
        s = section[name]
        results = [r[name] for r in section["results"]]
        assert s["goal_rate"] == sum(r["goal_reached"] for r in results) / 3
        assert s["fall_rate"] == sum(r["fell"] for r in results) / 3
        assert s["worst_cost"] == max(r["cost"] for r in results)
        assert s["median_cost"] == float(np.median([r["cost"] for r in results]))
        # the CoM's margin at T: inside the stance sole wherever the goal was reached (null: no foot down)
        margins = [-np.inf if r["final_support_margin_m"] is None else r["final_support_margin_m"] for r in results]
        assert all(m > 0 for m, r in zip(margins, results) if r["goal_reached"])
        median = float(np.median(margins))
        assert s["median_final_margin_m"] == (median if np.isfinite(median) else None)
    assert first["learned"]["final_support_margin_m"] == src["final"]["final_support_margin_m"]
    rows = list(csv.DictReader(io.StringIO((out / "samples.csv").read_text())))
    assert len(rows) == 6 and {r["controller"] for r in rows} == {"learned", "identity"}
    assert float(rows[0]["cost"]) == src["final"]["cost"] and rows[0]["mass_scale_torso"] == "1.0"
    assert float(rows[0]["final_support_margin_m"]) == src["final"]["final_support_margin_m"]
    assert "mujoco" in res.output and "goal" in res.output and "median margin at T" in res.output


def test_the_same_command_gives_the_same_files_serially_and_on_two_workers(run_dir):
    args = ["--backend", "mujoco", "--samples", "3", *ALL]
    _robustness(run_dir, *args, "--workers", "1", "--name", "s1")
    _robustness(run_dir, *args, "--workers", "1", "--name", "s2")
    _robustness(run_dir, *args, "--workers", "2", "--name", "p2")
    root = run_dir / "robustness"
    for f in ("robustness.json", "samples.csv"):
        assert (root / "s1" / f).read_bytes() == (root / "s2" / f).read_bytes() == (root / "p2" / f).read_bytes()
    # another seed draws other conditions
    _robustness(run_dir, *args, "--workers", "1", "--seed", "1", "--name", "seed1")
    assert (root / "seed1" / "robustness.json").read_bytes() != (root / "s1" / "robustness.json").read_bytes()
    # the default name comes from the options, and a second run does not overwrite the first
    _robustness(run_dir, "--backend", "mujoco", "--samples", "1", "--workers", "1")
    _robustness(run_dir, "--backend", "mujoco", "--samples", "1", "--workers", "1")
    assert (root / "nominal-n1-seed0" / "robustness.json").is_file() and (
        root / "nominal-n1-seed0-2" / "robustness.json"
    ).is_file()


def test_robustness_on_pybullet_perturbs_and_reproduces_the_evaluation(run_dir):
    res = runner.invoke(app, ["evaluate", str(run_dir), "--backend", "pybullet", "--quiet"])
    assert res.exit_code == 0, res.output
    ev = json.loads((run_dir / "evaluations" / "pybullet" / "result.json").read_text())
    _robustness(
        run_dir,
        "--backend",
        "pybullet",
        "--samples",
        "2",
        "--workers",
        "1",
        "--mass",
        "0.2",
        "--push",
        "60",
        "--name",
        "pb",
    )
    section = json.loads((run_dir / "robustness" / "pb" / "robustness.json").read_text())["backends"]["pybullet"]
    assert section["results"][0]["learned"]["cost"] == ev["final"]["cost"]
    assert section["results"][0]["identity"]["cost"] == ev["baseline"]["cost"]
    assert section["results"][1]["learned"]["cost"] != ev["final"]["cost"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--mass", "-0.1"], "Error: --mass must be a fraction in [0, 1): every mass stays > 0, got -0.1"),
        (["--friction", "1.5"], "Error: --friction must be a fraction in [0, 1): friction stays > 0, got 1.5"),
        (["--samples", "0"], "Error: --samples must be an integer >= 1, got 0"),
        (["--delay", "-1"], "Error: --delay must be a whole number of control steps >= 0, got -1"),
        (["--delay", "31"], "Error: --delay must be at most the episode's 30 control steps, got 31"),
        (["--push", "nan"], "Error: --push must be a force >= 0 N, got nan"),
        (
            ["--backend", "mujoko"],
            "Error: 'mujoko' is not a registered backend (registered: mujoco, pybullet). Did you mean 'mujoco'?",
        ),
        (["--name", "../x"], "Error: --name must be 1 to 100 letters"),
        (["--workers", "0"], "Error: --workers must be >= 1, got 0"),
    ],
)
def test_bad_input_is_one_error_line_and_leaves_no_directory(run_dir, args, message):
    before = sorted(p.name for p in (run_dir / "robustness").iterdir()) if (run_dir / "robustness").exists() else None
    res = runner.invoke(
        app,
        ["robustness", str(run_dir), "--backend", "mujoco", "--quiet", *args]
        if "--backend" not in args
        else ["robustness", str(run_dir), "--quiet", *args],
    )
    assert res.exit_code != 0
    assert res.output.startswith(message) and res.output.count("\n") == 1, res.output
    after = sorted(p.name for p in (run_dir / "robustness").iterdir()) if (run_dir / "robustness").exists() else None
    assert after == before


def test_a_directory_without_result_json_and_an_existing_name_are_errors(run_dir, tmp_path):
    res = runner.invoke(app, ["robustness", str(tmp_path), "--backend", "mujoco"])
    assert res.exit_code != 0 and res.output == f"Error: '{tmp_path}' has no result.json: it is not a finished run\n"
    assert not (tmp_path / "robustness").exists()
    _robustness(run_dir, "--backend", "mujoco", "--samples", "1", "--workers", "1", "--name", "taken")
    res = runner.invoke(app, ["robustness", str(run_dir), "--backend", "mujoco", "--samples", "1", "--name", "taken"])
    assert (
        res.exit_code != 0
        and res.output
        == f"Error: '{run_dir / 'robustness' / 'taken'}' exists already: choose another --name, or remove it\n"
    )


def test_a_backend_without_a_perturbation_is_an_error_naming_the_option(run_dir):
    from lccfw.backends.mujoco_ import MuJoCoRobot
    from lccfw.core.plugins import get_plugin_manager, reset

    class Stiff(MuJoCoRobot):
        backend_name = "stiff"
        perturbations = frozenset()

    class Plugin:
        @lccfw.hookimpl
        def lccfw_register_backends(self):
            return {"stiff": Stiff}

    reset()
    try:
        get_plugin_manager().register(Plugin(), name="stiff-plugin")
        get_registry.cache_clear()
        res = runner.invoke(app, ["robustness", str(run_dir), "--backend", "stiff", "--mass", "0.1", "--samples", "1"])
        assert res.exit_code != 0
        assert res.output.startswith("Error: backend 'stiff' does not support --mass (its perturbations: none;"), (
            res.output
        )
        quoted = doc_quote("docs/robustness.md", "backend 'X' does not support")  # as docs/robustness.md quotes it
        assert claimed_output(quoted, X="stiff").match(res.output.removeprefix("Error: ")), (quoted, res.output)
        # perturbations that are not the backend's (noise, delay) work on any backend
        res = runner.invoke(
            app,
            [
                "robustness",
                str(run_dir),
                "--backend",
                "stiff",
                "--delay",
                "1",
                "--samples",
                "2",
                "--workers",
                "1",
                "--quiet",
                "--name",
                "stiff",
            ],
        )
        assert res.exit_code == 0, res.output
    finally:
        reset()


def test_compare_shows_transfer_and_robustness_side_by_side(run_dir, tmp_path):
    from lccfw.analysis.comparison import format_table, load_record

    _robustness(run_dir, "--backend", "mujoco", "--samples", "2", "--workers", "1", "--mass", "0.1", "--name", "cmp")
    res = runner.invoke(app, ["evaluate", str(run_dir), "--backend", "pybullet", "--quiet"])
    assert res.exit_code == 0, res.output
    doc = json.loads((run_dir / "robustness" / "cmp" / "robustness.json").read_text())["backends"]["mujoco"]
    src = json.loads((run_dir / "result.json").read_text())
    ev = json.loads(sorted((run_dir / "evaluations").glob("pybullet*/result.json"))[0].read_text())
    for fmt in ("csv", "markdown", "json"):
        res = runner.invoke(app, ["compare", str(run_dir), "--format", fmt, "--plot", str(tmp_path / "o.png")])
        assert res.exit_code == 0, res.output
    table = json.loads(format_table([load_record(run_dir)], "json"))[0]
    assert table["learned reaches the goal on mujoco"] == src["final"]["goal_reached"]
    assert table["learned reaches the goal on pybullet"] == ev["final"]["goal_reached"]
    assert table["robustness samples [cmp on mujoco]"] == 2
    assert table["goal rate learned [cmp on mujoco]"] == doc["learned"]["goal_rate"]
    assert table["fall rate W = I [cmp on mujoco]"] == doc["identity"]["fall_rate"]
    # the support margins at T (how near the learned stand is to tipping over), in millimetres
    margin = doc["learned"]["median_final_margin_m"]
    assert table["median margin at T learned [mm] [cmp on mujoco]"] == (
        "-" if margin is None else round(1000 * margin, 3)
    )
    final = src["final"]["final_support_margin_m"]
    assert table["support margin at T learned [mm]"] == ("-" if final is None else round(1000 * final, 3))
    rows = list(
        csv.reader(
            io.StringIO(
                runner.invoke(
                    app, ["compare", str(run_dir), "--format", "csv", "--plot", str(tmp_path / "o.png")]
                ).stdout
            )
        )
    )
    assert ["goal rate learned [cmp on mujoco]", f"{doc['learned']['goal_rate']:.4g}"] in rows


def test_an_evaluation_that_fails_leaves_another_ones_results_and_takes_the_next_free_name(
    run_dir, tmp_path, monkeypatch
):
    """Two evaluations of one run at once: each takes its own directory with mkdir (no
    check-then-create), and a failing one removes only its own, never the robustness/ folder the
    other is writing into (simulated: the failing evaluation finds the other's files appear)."""
    import shutil

    import lccfw.analysis.robustness as rob

    run = tmp_path / "run"
    shutil.copytree(run_dir, run, ignore=shutil.ignore_patterns("robustness"))
    options = rob.RobustnessOptions(samples=1)

    def other_appears_then_fail(out, *args):
        assert out == run / "robustness" / options.default_name()
        (out.parent / f"{options.default_name()}-2").mkdir()  # the other evaluation, started meanwhile
        (out.parent / f"{options.default_name()}-2" / "robustness.json").write_text("{}")
        raise RuntimeError("engine failed")

    monkeypatch.setattr(rob, "_evaluate_into", other_appears_then_fail)
    with pytest.raises(RuntimeError):
        rob.robustness_run(run, options, backends=["mujoco"], workers=1)
    assert sorted(p.name for p in (run / "robustness").iterdir()) == [f"{options.default_name()}-2"]
    monkeypatch.undo()
    rob.robustness_run(run, options, backends=["mujoco"], workers=1)  # the first free name
    assert sorted(p.name for p in (run / "robustness").iterdir()) == [
        options.default_name(),
        f"{options.default_name()}-2",
    ]
    rob.robustness_run(run, options, backends=["mujoco"], workers=1)
    assert (run / "robustness" / f"{options.default_name()}-3" / "robustness.json").is_file()


def test_the_summary_median_margin_counts_no_foot_down_as_minus_infinity_and_writes_null():
    from lccfw.analysis.robustness import _episode, _summary
    from lccfw.core.records import EpisodeResult

    def result(margin, goal):
        return EpisodeResult(
            cost=1.0,
            joint_costs=np.zeros(3),
            fell=not goal,
            time_on_ground_s=0.0,
            longest_unsupported_s=0.0,
            final_errors=np.zeros(3),
            one_leg_stand=goal,
            one_leg_time_s=0.0,
            com_drift=0.0,
            goal_reached=goal,
            final_support_margin_m=margin,
        )

    finite = [result(0.002, True), result(-0.001, False), result(0.0005, True)]
    assert _summary(finite)["median_final_margin_m"] == 0.0005
    assert [_episode(r)["final_support_margin_m"] for r in finite] == [0.002, -0.001, 0.0005]
    mostly_down = [result(-np.inf, False), result(-np.inf, False), result(0.002, True)]
    assert _summary(mostly_down)["median_final_margin_m"] is None  # the median sample has no foot down
    assert _episode(mostly_down[0])["final_support_margin_m"] is None
    assert json.loads(json.dumps(_summary(mostly_down), allow_nan=False))["median_final_margin_m"] is None
