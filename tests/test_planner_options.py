"""Planner options: typed and validated, named by each spec, offered as CLI flags in one place.

A toy planner with an option of its own (one module-level options type + one PlannerSpec)
shows the whole path: the option appears as a flag of ``activehof plan`` and reaches the
planner built for the episode.
"""

from __future__ import annotations

import dataclasses
import json
import re
from typing import Literal

import numpy as np
import pytest
import trimesh

from activehof.cli import build_parser, main
from activehof.cli.episode_args import planner_flags
from activehof.configs import flat_options, flat_values, literal_values, option
from activehof.planning.episode import EpisodeSettings
from activehof.planning.options import (
    ActiveHOFCoverOptions,
    ActiveHOFOptions,
    CoverageOptions,
    CoverOptions,
    InfoGainOptions,
    PlannerOptions,
)
from activehof.planning.registry import (
    REGISTRY,
    PlannerInputs,
    PlannerSpec,
    make_planner,
    planner_spec,
    register_planner,
)
from activehof.planning.scene import PlanningScene, plan

OPTION_TYPES = sorted({type(spec.options) for spec in REGISTRY.values()}, key=str)


def _value_at(config, path):
    for part in path:
        config = getattr(config, part)
    return config


@pytest.mark.parametrize("kind", OPTION_TYPES, ids=lambda t: t.__name__)
def test_an_unknown_string_in_any_planner_options_names_the_field_and_the_values(kind):
    for opt in flat_options(kind):
        allowed = literal_values(opt.annotation)
        if not allowed:
            continue
        config = kind()
        owner_path, field = opt.path[:-1], opt.path[-1]
        owner = _value_at(config, owner_path)
        with pytest.raises(ValueError) as exc:
            dataclasses.replace(owner, **{field: "exakt"})
        message = str(exc.value)
        assert f"{type(owner).__name__}.{field} = 'exakt' is not allowed" in message
        assert all(repr(v) in message for v in allowed)


def test_episode_settings_refuse_an_unknown_stop_and_keep_no_planner_option():
    with pytest.raises(ValueError, match=r"EpisodeSettings\.stop = 'never' is not allowed; "
                                         r"choose one of 'own', 'true', 'calibrated'"):
        EpisodeSettings(stop="never")
    with pytest.raises(TypeError):
        EpisodeSettings(visibility="hpr")  # type: ignore[call-arg]


@pytest.mark.parametrize(("make", "message"), [
    (lambda: CoverageOptions(resolution=0), "CoverageOptions.resolution must be at least 1, got 0"),
    (lambda: ActiveHOFOptions(carve_fraction=1.0),
     "ActiveHOFOptions.carve_fraction must be in [0, 1), got 1.0"),
    (lambda: ActiveHOFOptions(motion_weight=-1.0),
     "ActiveHOFOptions.motion_weight must be at least 0, got -1.0"),
    (lambda: CoverOptions(time_limit=0.0), "CoverOptions.time_limit must be positive, got 0.0"),
    (lambda: CoverOptions(alternatives=3), "use the cover order 'tour'"),
])
def test_numbers_out_of_range_are_refused_naming_the_field(make, message):
    with pytest.raises(ValueError) as exc:
        make()
    assert message in str(exc.value)


def test_a_spec_takes_options_of_its_own_type_only():
    spec = planner_spec("info-gain")
    assert spec.with_options(InfoGainOptions(metric="occlusion-aware")).options.metric == (
        "occlusion-aware")
    with pytest.raises(TypeError, match="planner 'info-gain' takes InfoGainOptions, got "
                                        "ActiveHOFOptions"):
        spec.with_options(ActiveHOFOptions())
    with pytest.raises(ValueError, match="unknown planner option resolutoin"):
        planner_spec("oracle").configured(resolutoin=12)
    # A name only other planners have is left alone (one set of flags serves every planner).
    assert planner_spec("random").configured(visibility="hpr").options == (
        planner_spec("random").options)


def test_flat_names_reach_the_nested_cover_options():
    spec = planner_spec("active-hof-cover").configured(cover_order="tour", cover_alternatives=3,
                                                      visibility="hpr")
    assert isinstance(spec.options, ActiveHOFCoverOptions)
    assert spec.options.cover == CoverOptions(order="tour", alternatives=3)
    assert flat_values(spec.options)["cover_alternatives"] == 3
    assert spec.options.visibility == "hpr"


def test_make_planner_builds_with_the_options_of_the_spec(box_mesh):
    scene = PlanningScene.from_mesh(box_mesh, size=32, gt_points=200, gt_reference=16)
    oracle = make_planner(planner_spec("oracle").configured(resolution=7), scene.viewspace,
                          ground_truth=scene.ground_truth)
    assert oracle.settings.resolution == 7  # type: ignore[attr-defined]
    info = make_planner(planner_spec("info-gain").configured(ig_metric="average-entropy"),
                        scene.viewspace)
    assert info.metric == "average-entropy"  # type: ignore[attr-defined]


def test_options_written_in_a_planner_s_name_are_read_as_their_types_and_reach_it(box_mesh):
    scene = PlanningScene.from_mesh(box_mesh, size=32, gt_points=200, gt_reference=16)
    pb = make_planner(planner_spec("pb-nbv@sectors=2@max_clusters=3"), scene.viewspace)
    assert (pb.config.beta, pb.config.t_max) == (2, 3)  # type: ignore[attr-defined]
    assert make_planner("pb-nbv", scene.viewspace).config.beta == 4  # type: ignore[attr-defined]
    spec = planner_spec("active-hof@visibility=hpr@resolution=32")
    assert (spec.options.visibility, spec.options.resolution) == ("hpr", 32)  # type: ignore
    assert (spec.name, spec.label) == ("active-hof", "Active-HOF (pred. points) (visibility=hpr, "
                                                     "resolution=32)")
    # the name's own settings override the defaults given beside it (an experiment's config)
    assert planner_spec("oracle@resolution=9", resolution=7).options.resolution == 9  # type: ignore
    assert planner_spec("oracle", resolution=7).options.resolution == 7  # type: ignore


@pytest.mark.parametrize("name, message", [
    ("pb-nbv@beta=2", "one of its options (sectors, max_clusters)"),
    ("pb-nbv@sectors", "write pb-nbv@OPTION=VALUE"),
    ("pb-nbv@sectors=two", "takes a whole number, got 'two'"),
    ("pb-nbv@sectors=0", "sectors must be at least 1"),
    ("random@seed=1", "no options"),
    ("active-hof@visibility=fastest", "choose one of 'fast', 'hpr'"),
    ("nope@sectors=2", "unknown planner 'nope'"),
])
def test_a_bad_option_in_a_planner_s_name_is_refused_naming_it(name, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        planner_spec(name)


# --- a toy planner with an option of its own ------------------------------------------------

@dataclasses.dataclass(frozen=True)
class ToyOptions(PlannerOptions):
    """The toy's options: which end of the candidates it takes."""

    toy_end: Literal["first", "last"] = option("first", "toy planner: the candidate it takes")


class ToyPlanner:
    """Takes the first or the last candidate, as its options say."""

    name = "toy"
    built_with: list[ToyOptions] = []

    def __init__(self, options: ToyOptions):
        self.options = options
        ToyPlanner.built_with.append(options)

    def reset(self, observation) -> None:
        pass

    def update(self, observation) -> None:
        pass

    def next_view(self, candidates: np.ndarray) -> int:
        return 0 if self.options.toy_end == "first" else len(candidates) - 1

    def predicted_coverage(self) -> float | None:
        return None


def _build_toy(inputs: PlannerInputs) -> ToyPlanner:
    return ToyPlanner(inputs.options_as(ToyOptions))


@pytest.fixture()
def toy_registered():
    spec = register_planner(PlannerSpec("toy", "Toy", "the first or last candidate",
                                        _build_toy, options=ToyOptions()))
    ToyPlanner.built_with.clear()
    yield spec
    del REGISTRY["toy"]


def test_a_new_planner_option_becomes_a_plan_flag_and_reaches_the_planner(toy_registered,
                                                                            tmp_path, capsys):
    assert "toy_end" in planner_flags()
    plan_help = build_parser()._subparsers._group_actions[0].choices["plan"].format_help()
    assert "--toy-end {first,last}" in plan_help and "the candidate it takes" in plan_help
    mesh = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    mesh.apply_translation([0, 0, 0.05])
    mesh.export(tmp_path / "box.ply")
    argv = ["plan", str(tmp_path / "box.ply"), "--planner", "toy", "--candidates", "6",
            "--size", "32", "--max-views", "2", "--out", str(tmp_path / "out"), "--json"]
    assert main([*argv, "--toy-end", "last"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert ToyPlanner.built_with == [ToyOptions(toy_end="last")]
    assert summary["options"] == {"toy_end": "last"}
    assert summary["views"] == 2
    assert main([*argv, "--toy-end", "middle"]) == 2
    assert "invalid choice: 'middle'" in capsys.readouterr().err


def test_a_flag_not_given_keeps_the_planners_own_default(toy_registered, box_mesh):
    REGISTRY["toy"] = dataclasses.replace(toy_registered, options=ToyOptions(toy_end="last"))
    args = build_parser().parse_args(["plan", "m.ply", "--planner", "toy", "--out", "o"])
    from activehof.cli.episode_args import planner_from_args

    assert planner_from_args(args, "toy").options == ToyOptions(toy_end="last")
    scene = PlanningScene.from_mesh(box_mesh, size=32, gt_points=200, gt_reference=16)
    record, _ = plan(scene, planner_from_args(args, "toy"),
                     EpisodeSettings(max_views=2, candidates=5, fixed_candidates=True))
    assert [s.index for s in record.steps] == [-1, 4]


def test_a_command_s_own_default_gives_way_to_a_flag_and_a_switch_has_three_states():
    """``replay`` carves at 0.2 unless ``--carve-fraction`` is given; ``fit_reconstruction``
    is None (the planner's default) until ``--fit-reconstruction`` or
    ``--no-fit-reconstruction`` says, and a planner's name reads it as a switch."""
    from activehof.cli.episode_args import planner_from_args

    def options(*flags: str, **defaults):
        args = build_parser().parse_args(["replay", "cap", "--planner", "active-hof-hull",
                                          "--out", "o", *flags])
        return planner_from_args(args, "active-hof-hull", **defaults).options

    assert options(carve_fraction=0.2).carve_fraction == 0.2
    assert options("--carve-fraction", "0", carve_fraction=0.2).carve_fraction == 0.0
    assert options().fit_reconstruction is None
    assert options("--fit-reconstruction").fit_reconstruction is True
    assert options("--no-fit-reconstruction").fit_reconstruction is False
    assert planner_spec("active-hof@fit_reconstruction=no").options.fit_reconstruction is False


def test_plan_flags_check_their_bounds_before_any_work(tmp_path, capsys):
    for flag, value, message in [("--resolution", "0", "--resolution: must be at least 1, got 0"),
                                 ("--carve-fraction", "1", "must be in [0, 1), got 1"),
                                 ("--resolution", "x", "expected an integer, got 'x'")]:
        code = main(["plan", "missing.ply", flag, value, "--out", str(tmp_path / "o")])
        assert code == 2 and message in capsys.readouterr().err
    # Cover alternatives need a tour order: refused by CoverOptions, as a one-line error.
    code = main(["plan", "missing.ply", "--planner", "active-hof-cover",
                 "--cover-alternatives", "3", "--out", str(tmp_path / "o")])
    assert code == 2 and "use the cover order 'tour'" in capsys.readouterr().err


def test_the_planning_service_splits_its_options_between_the_episode_and_the_planner():
    from activehof.serve.sessions import ServiceError, configured_planner, episode_settings

    options = {"alpha": 0.8, "seed": 3, "cover_order": "tour", "visibility": "hpr",
               "resolution": 16}
    settings = episode_settings(options, "active-hof-cover", None)
    assert (settings.alpha, settings.seed) == (0.8, 3)
    spec = configured_planner(options, planner_spec("active-hof-cover"))
    assert spec.options == ActiveHOFCoverOptions(resolution=16, visibility="hpr",
                                                 cover=CoverOptions(order="tour"))
    with pytest.raises(ServiceError, match=r"options: CoverageOptions\.resolution must be at "
                                           r"least 1, got 0") as exc:
        configured_planner({"resolution": 0}, planner_spec("oracle"))
    assert exc.value.code == "INVALID_ARGUMENT"
