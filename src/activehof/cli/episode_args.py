"""The planner options and episode settings of ``plan``, ``replay`` and ``demo``, in one place.

The planner flags are derived from the options types of the registered planners
(:mod:`activehof.planning.options`): each :func:`~activehof.configs.option` field becomes
``--`` + its flat name with dashes, a ``Literal`` its choices, its bounds the argument's check
and its help line the flag's help. A flag not given leaves the planner's own default; a flag
that the chosen planner has no option for is ignored (``--visibility`` for ``info-gain``).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, cast

from activehof.cli.common import bounded_number
from activehof.configs import is_switch

if TYPE_CHECKING:
    from activehof.configs import FlatOption
    from activehof.planning.episode import EpisodeSettings, StopRule
    from activehof.planning.registry import PlannerSpec


def planner_flags() -> dict[str, FlatOption]:
    """The CLI options of every registered planner by flat name, in registry order. Planners
    whose options share a name share its flag, so they must agree on its type, default and
    help (a TypeError names the two that differ)."""
    from activehof.configs import flat_options
    from activehof.planning.registry import REGISTRY

    flags: dict[str, tuple[str, FlatOption]] = {}
    for spec in REGISTRY.values():
        for opt in flat_options(type(spec.options)):
            if not opt.metadata.get("cli", True):
                continue
            owner, seen = flags.setdefault(opt.name, (spec.name, opt))
            if (seen.annotation, seen.default, dict(seen.metadata)) != (
                    opt.annotation, opt.default, dict(opt.metadata)):
                raise TypeError(f"planner option {opt.name!r} of {spec.name!r} differs from the "
                                f"one of {owner!r}: one flag cannot serve both; rename one")
    return {name: opt for name, (_, opt) in flags.items()}


def _bounded(kind: type, opt: FlatOption) -> Callable[[str], Any]:
    """argparse type: a number of ``kind`` within the option's bounds (the message says them)."""
    return bounded_number(kind, opt.metadata.get("bounds"))


def add_planner_options(p: argparse.ArgumentParser) -> None:
    """One flag per planner option of the registered planners (:func:`planner_flags`)."""
    for name, opt in planner_flags().items():
        kwargs: dict[str, Any] = {"help": opt.metadata["help"], "default": argparse.SUPPRESS}
        if opt.metadata.get("metavar"):
            kwargs["metavar"] = opt.metadata["metavar"]
        if opt.choices:
            kwargs["choices"] = opt.choices
        elif is_switch(opt.annotation):
            kwargs["action"] = argparse.BooleanOptionalAction
        elif opt.annotation in (int, float):
            kwargs["type"] = _bounded(opt.annotation, opt)
        p.add_argument("--" + name.replace("_", "-"), dest=name, **kwargs)


def planner_from_args(args: argparse.Namespace, planner: str, **defaults: Any) -> PlannerSpec:
    """The registered ``planner`` with the options its flags gave (the others its defaults).

    defaults: the command's own defaults of some options by flat name, where a flag not given
    should not take the planner's (``replay`` carves by real masks)."""
    from activehof.planning.registry import planner_spec

    flags = planner_flags()
    return planner_spec(planner).configured(
        **{**defaults, **{name: value for name, value in vars(args).items() if name in flags}})


def resolve_stop(requested: str | None, planner: str, predictor: Any) -> StopRule:
    """The stopping rule to run: ``requested``, else "calibrated" where the predictor's model
    calibrates the planner (or the planner plans without a model), else "own" with a note."""
    from activehof.planning.registry import planner_spec
    from activehof.planning.scene import calibrated_or_own

    if requested is not None:
        return cast("StopRule", requested)  # argparse's choices checked it
    if calibrated_or_own(planner_spec(planner),
                         getattr(predictor, "calibration", None)) == "calibrated":
        return "calibrated"
    print(f"note: the model has no calibration for {planner}: stopping on its own estimate "
          "(fit one with `activehof calibrate`)", file=sys.stderr)
    return "own"


EPISODE_ARGS = {"alpha": "coverage", "max_views": "max_views", "seed": "seed",
                "candidates": "candidates", "epsilon": "epsilon",
                "fixed_candidates": "fixed_candidates"}
"""EpisodeSettings fields read from the parsed arguments a command has (field: argument)."""


def settings_from_args(args: argparse.Namespace, planner: str, predictor: Any = None,
                       **fixed: Any) -> EpisodeSettings:
    """The episode settings of one episode of ``planner`` from the arguments the command has.

    fixed: settings the command decides itself (``progress``, a capped ``max_views``, the
    demo's ``stop``); the stop is otherwise ``--stop`` or :func:`resolve_stop`'s default.
    """
    from activehof.planning.episode import EpisodeSettings

    values = {name: getattr(args, arg) for name, arg in EPISODE_ARGS.items() if hasattr(args, arg)}
    if "stop" not in fixed:
        values["stop"] = resolve_stop(getattr(args, "stop", None), planner, predictor)
    return EpisodeSettings(**{**values, **fixed})


def summary_options(spec: PlannerSpec) -> dict[str, Any]:
    """What a command's JSON summary says of the planner's options: all of them by flat name,
    the carve fraction on its own (0 for the planners that do not carve), and whether the
    reconstruction is fitted to the images (``fit_reconstruction`` resolved: its default
    None is on for the planners that read no depth)."""
    from activehof.configs import flat_values

    options = flat_values(spec.options)
    fit_config = getattr(spec.build, "fit_config", None)
    carves = getattr(spec.build, "carving", None) is not None
    return {"carve_fraction": options.get("carve_fraction", 0.0) if carves else 0.0,
            "reconstruction_fitted": fit_config is not None
            and fit_config(spec.options) is not None, "options": options}
