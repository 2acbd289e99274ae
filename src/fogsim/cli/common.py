"""Argument helpers shared by the CLI commands."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path

from fogsim.camera.intrinsics import Intrinsics
from fogsim.errors import FogsimInputError
from fogsim.physics.fog import ANGSTROM_EXPONENT_RANGE, Fog
from fogsim.physics.visibility import FOGGY_CITYSCAPES_BETAS_PER_M


def finite_float(name: str, *, positive: bool = False, bounds: tuple[float, float] | None = None,
                 why: str = ""):
    """argparse type: a finite number (``positive``: > 0; ``bounds``: within ``[lo, hi]``, with
    ``why`` appended to the error); one-line errors naming the option."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {text}")
        if positive and not v > 0:
            raise argparse.ArgumentTypeError(f"{name} must be > 0, got {text}")
        if bounds is not None and not bounds[0] <= v <= bounds[1]:
            raise argparse.ArgumentTypeError(f"{name} must lie in [{bounds[0]:g}, {bounds[1]:g}]"
                                             f"{why}, got {text}")
        return v

    return parse


#: Accepted ``--angstrom`` exponents q. Real extinction lies in about [-1, 4] (fog ~0, haze
#: 0.3-1.3, Rayleigh 4, large-particle dust slightly negative; docs/physics.md); the range is
#: wider for experiments, yet keeps (lambda/550 nm)^-q finite and meaningful for 400-1600 nm.
ANGSTROM_RANGE = ANGSTROM_EXPONENT_RANGE


def positive_float(name: str):
    """argparse type: a finite number > 0."""
    return finite_float(name, positive=True)


def nonnegative_int(name: str, lo: int = 0, hi: int | None = None, why: str = ""):
    """argparse type: an integer >= ``lo`` (seeds: >= 0, counts: >= 1) and, with ``hi``,
    <= ``hi`` (``why`` appended to the lower-bound error)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"{name} must be >= {lo}{why}, got {v}")
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"{name} must be <= {hi}, got {v}")
        return v

    return parse


def deprecated_alias(new_flag: str, remove_in: str = "0.3"):
    """argparse action for an old option spelling: stores like ``new_flag`` and notes a
    deprecation that :func:`warn_deprecations` shows as one warning line."""

    class _Alias(argparse.Action):
        def __call__(self, parser, namespace, values, option_string=None):
            setattr(namespace, self.dest, values)
            notes = list(getattr(namespace, "deprecations", []) or [])
            notes.append(f"{option_string} is deprecated and will be removed in fogsim {remove_in}; "
                         f"use {new_flag}")
            namespace.deprecations = notes

    return _Alias


def warn_deprecations(args: argparse.Namespace) -> None:
    """One ``FutureWarning`` per deprecated spelling used on the command line."""
    import warnings

    for note in getattr(args, "deprecations", []) or []:
        warnings.warn(note, FutureWarning, stacklevel=2)


def mor_type(flag: str):
    """argparse type of a MOR option (``translate --mor``, ``defog --mor-out``): a finite number
    >= :data:`~fogsim.learn.translator.MIN_MOR_M` (below, no fog is that dense and the extinction
    overflows the network's float32); one bound and one message for every command."""
    def parse(text: str) -> float:
        from fogsim.learn.translator import MIN_MOR_M  # no torch

        v = finite_float(flag, positive=True)(text)
        if v < MIN_MOR_M:
            raise argparse.ArgumentTypeError(f"{flag} must be >= {MIN_MOR_M:g} m (no fog is that "
                                             f"dense), got {text}")
        return v
    return parse


def given(args: argparse.Namespace, dest: str) -> bool:
    """Whether the command line gave option ``dest`` (``fogsim.cli.main`` records them; a
    namespace built another way counts nothing as given)."""
    return dest in (getattr(args, "given", None) or ())


def warn_no_effect(args: argparse.Namespace, dests: Sequence[str | tuple[str, str]], why: str) -> None:
    """One warning naming the options among ``dests`` (a dest, or ``(dest, "--flag")`` where the
    flag is spelt otherwise) that the command line gave although they have no effect ``why``
    (e.g. "without --night"): a flag that silently changes nothing is worse than a line saying so."""
    import warnings

    pairs = [(d, f"--{d.replace('_', '-')}") if isinstance(d, str) else d for d in dests]
    flags = [flag for d, flag in pairs if given(args, d)]
    if flags:
        warnings.warn(f"{', '.join(flags)} {'has' if len(flags) == 1 else 'have'} no effect {why} "
                      "(ignored)", UserWarning, stacklevel=2)


class _ModeAction(argparse.Action):
    """``--mode physical|reference``; the old word ``linear`` is kept for one release."""

    deprecated_choices = ("linear",)

    def __call__(self, parser, namespace, values, option_string=None):
        if values == "linear":
            notes = list(getattr(namespace, "deprecations", []) or [])
            notes.append(f"{option_string} linear is deprecated and will be removed in fogsim 0.3; "
                         "use --mode physical (the same physical linear-light mode)")
            namespace.deprecations = notes
            values = "physical"
        setattr(namespace, self.dest, values)


#: What ``--mode`` means in the commands that fog from geometry (``fogsim image``, ``cityscapes``).
MODE_HELP_GEOMETRY = ("exact geometry, composition in linear light",
                      "Foggy Cityscapes / Synscapes exactly (sRGB values, 1-based grid, fx for both axes)")
#: ... and in ``fogsim compose`` (a given transmittance: no geometry).
MODE_HELP_COMPOSE = ("compose in linear light", "on sRGB code values")


def add_mode_argument(g, default: str = "physical", help_extra: str = "",
                      modes: tuple[str, str] = MODE_HELP_GEOMETRY) -> None:
    """``--mode``: one word for the image modes in every command (``physical`` | ``reference``);
    ``modes``: what each means in this command (physical, reference), e.g.
    :data:`MODE_HELP_COMPOSE` where there is no geometry."""
    g.add_argument("--mode", choices=("physical", "reference", "linear"), default=default,
                   action=_ModeAction, metavar="{physical,reference}",
                   help=f"physical: {modes[0]}{' (default)' if default == 'physical' else ''}; "
                   f"reference: {modes[1]}{' (default)' if default == 'reference' else ''}{help_extra}")


def output_root(text: str) -> str:
    """argparse type of a dataset command's ``-o`` output root: a non-empty folder name (an empty
    string would silently mean the current folder; ``.`` says so)."""
    if not str(text).strip():
        raise argparse.ArgumentTypeError("-o must name the output folder ('.' for the current "
                                         "one), got an empty string")
    return text


def add_engine_arguments(p: argparse.ArgumentParser) -> None:
    """``--workers``, ``--engine``, ``--ray-address``: the same for every dataset command."""
    g = p.add_argument_group("engine (docs/scaling.md)")
    g.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local: a process pool on this machine (default); ray: a Ray cluster "
                   "(pip install 'fogsim[ray]'); input and output roots must then be on a "
                   "filesystem every node sees at the same path")
    g.add_argument("--workers", type=nonnegative_int("--workers", 1), default=None, metavar="N",
                   help="local: N parallel processes (default 1); ray: at most N frames in flight "
                   "on the cluster (default: as many as its CPUs run, one CPU per frame)")
    g.add_argument("--ray-address", metavar="ADDR",
                   help="Ray cluster: host:port, ray://host:port or auto (default: $RAY_ADDRESS; "
                   "with neither, a private one-node Ray is started, with a warning)")


class _PresetAction(argparse.Action):
    """``--preset`` is a density; a command whose old ``--preset`` meant something else keeps
    that old meaning for the old values for one release (with a deprecation line)."""

    legacy: dict = {}

    def __call__(self, parser, namespace, values, option_string=None):
        vals = values if isinstance(values, list) else [values]
        old = [v for v in vals if v in self.legacy.get("choices", ())]
        if old:
            if len(vals) != 1:
                parser.error(f"--preset: mixes densities and the old {self.legacy['new']} values")
            setattr(namespace, self.legacy["dest"], old[0])
            notes = list(getattr(namespace, "deprecations", []) or [])
            notes.append(f"--preset {old[0]} is deprecated and will be removed in fogsim 0.3; use "
                         f"{self.legacy['new']} {old[0]} (--preset is a fog density everywhere)")
            namespace.deprecations = notes
            return
        setattr(namespace, self.dest, values)


def add_fog_arguments(p: argparse.ArgumentParser, *, multiple: bool = True, required: bool = True,
                      height: bool = True, field: bool | None = None,
                      legacy_preset: dict | None = None) -> None:
    """The fog arguments every command shares: one density (``--mor``, ``--beta`` or
    ``--preset``; several with ``multiple``), ``--contrast``, ``--angstrom`` and, where the
    command can use it, height fog (``--height-fog``, ``--fog-top``)."""
    g = p.add_argument_group("fog (give one density)" if required else "fog")
    nargs = "+" if multiple else None
    g.add_argument("--mor", type=positive_float("--mor"), nargs=nargs, metavar="M",
                   help="meteorological optical range in metres (visibility at --contrast)")
    g.add_argument("--beta", type=positive_float("--beta"), nargs=nargs, metavar="B",
                   help="extinction coefficient in 1/m (Foggy Cityscapes: 0.005 0.01 0.02)")
    preset_kw: dict = {}
    choices = sorted(FOGGY_CITYSCAPES_BETAS_PER_M)
    if legacy_preset:
        action = type("_Preset", (_PresetAction,), {"legacy": legacy_preset,
                                                    "deprecated_choices": legacy_preset["choices"]})
        preset_kw = {"action": action, "metavar": "{" + ",".join(choices) + "}"}
        choices = choices + list(legacy_preset["choices"])
    g.add_argument("--preset", choices=choices, nargs=nargs, **preset_kw,
                   help="Foggy Cityscapes density: light (beta 0.005), medium (0.01), dense (0.02)")
    g.add_argument("--contrast", type=finite_float("--contrast"), default=0.05,
                   help="contrast threshold that defines --mor: 0.05 (MOR, default) or 0.02 "
                        "(Koschmieder visual range)")
    g.add_argument("--angstrom", metavar="Q", default=0.0,
                   type=finite_float("--angstrom", bounds=ANGSTROM_RANGE,
                                     why=" (real fog and aerosols: about -1 to 4)"),
                   help="wavelength exponent q of beta ~ lambda^-q (0: grey fog, default; "
                        "0.3-1.3: haze; 4: Rayleigh; accepted "
                        f"{ANGSTROM_RANGE[0]:g} to {ANGSTROM_RANGE[1]:g}). Negative values in "
                        "exponent form need '=': --angstrom=-1e-1")
    if height:
        g.add_argument("--height-fog", type=positive_float("--height-fog"), metavar="H_M",
                       help="ground fog: extinction decays as exp(-z/H_M) with height; the density "
                       "options then give the ground level")
        g.add_argument("--fog-top", type=positive_float("--fog-top"), metavar="M",
                       help="height fog: top of the fog layer above the ground (default: none)")
    if height if field is None else field:
        g.add_argument("--fog-field", metavar="SPEC",
                       help="heterogeneous 3-D fog: a generator (banks, patches, ground, valley, "
                       "gradient) with options, e.g. banks:coverage=0.4,bank_size_m=60 or "
                       "gradient:far_mor_m=600, a saved field.npz, or a NanoVDB file "
                       "fog.nvdb[:grid=density,up=y,scale_m=0.01] (pip install 'fogsim[vdb]'); "
                       "the density options give "
                       "the reference density (docs/heterogeneous.md)")
        g.add_argument("--fog-seed", type=nonnegative_int("--fog-seed"), default=0, metavar="N",
                       help="seed of the --fog-field generator (default 0)")


def fogs_from_args(args: argparse.Namespace, default: list[Fog] | None = None) -> list[Fog]:
    """The homogeneous fogs (ground level, for height fog) of the density options, as stated."""
    chosen = [n for n in ("mor", "beta", "preset") if getattr(args, n) is not None]
    if hasattr(args, "fog_seed") and not getattr(args, "fog_field", None):
        warn_no_effect(args, ["fog_seed"], "without --fog-field")
    if not chosen and default is not None:
        # the default densities are stated as they are; the medium's colour still applies
        warn_no_effect(args, ["contrast"], "without --mor, --beta or --preset (it states how a "
                       "given visibility is read; the default densities are fixed)")
        if given(args, "angstrom"):
            return [f.with_(angstrom_exponent=args.angstrom) for f in default]
        return default
    if len(chosen) != 1:
        raise FogsimInputError("give exactly one of --mor, --beta or --preset")

    def as_list(v):
        return v if isinstance(v, list) else [v]

    kw = {"angstrom_exponent": args.angstrom}
    if args.mor is not None:
        return [Fog.from_mor(m, contrast=args.contrast, **kw) for m in as_list(args.mor)]
    kw["contrast"] = args.contrast  # how {mor} names and records report the visibility
    if args.beta is not None:
        return [Fog.from_beta(b, **kw) for b in as_list(args.beta)]
    return [Fog.from_beta(FOGGY_CITYSCAPES_BETAS_PER_M[n], **kw) for n in as_list(args.preset)]


def media_from_args(args: argparse.Namespace, default: list[Fog] | None = None) -> list:
    """The media of the fog options: homogeneous :class:`Fog`, or
    :class:`~fogsim.physics.heterogeneous.ExponentialHeightFog` with ``--height-fog``.

    ``fogsim render --fog height`` asks for a height fog of the renderer's default scale height
    without ``--height-fog``: there ``--fog-top`` is taken, and the fogs come back homogeneous for
    the command to shape (with ``args.fog_top``)."""
    fogs = fogs_from_args(args, default)
    h = getattr(args, "height_fog", None)
    top = getattr(args, "fog_top", None)
    spec = getattr(args, "fog_field", None)
    if spec is not None:
        if h is not None or top is not None:
            raise FogsimInputError("give --fog-field or --height-fog/--fog-top, not both (a ground "
                                   "fog field: --fog-field ground:scale_height_m=H,top_m=T)")
        from fogsim.physics.field_spec import field_from_spec

        return [field_from_spec(spec, f, seed=args.fog_seed) for f in fogs]
    if h is None:
        kind = getattr(args, "fog", None)  # fogsim render's --fog
        if top is not None and kind != "height":
            also = f" or --fog height too (not --fog {kind})" if kind is not None else " too"
            raise FogsimInputError(f"--fog-top is the top of a height fog: give --height-fog{also}")
        return fogs
    from fogsim.physics.heterogeneous import ExponentialHeightFog

    return [ExponentialHeightFog(f, h, top_m=top if top is not None else math.inf) for f in fogs]


def ground_fog(medium) -> Fog:
    """The homogeneous fog a medium was stated with (itself, a height fog's ground level, a
    field's reference density)."""
    if isinstance(medium, Fog):
        return medium
    if hasattr(medium, "ground_fog"):
        return medium.ground_fog()
    return getattr(medium, "_given_fog", None) or medium.fog


def parse_intrinsics(text: str) -> Intrinsics:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise FogsimInputError(f"--intrinsics {text!r}: expected fx,fy,cx,cy in pixels") from None
    if len(vals) != 4:
        raise FogsimInputError(f"--intrinsics {text!r}: expected four numbers fx,fy,cx,cy")
    return Intrinsics(fx=vals[0], fy=vals[1], cx=vals[2], cy=vals[3], pixel_origin=0)


def format_output(template: str, fog, many: bool) -> Path:
    """Fill ``{beta}`` / ``{mor}`` placeholders (of a medium's ground fog); several fogs need at
    least one placeholder."""
    import string

    fog = ground_fog(fog)
    unknown = FogsimInputError(f"-o {template}: only {{mor}} and {{beta}} placeholders are known")
    try:
        fields = list(string.Formatter().parse(template))
    except ValueError:  # a lone { or }
        raise unknown from None
    # only plain {mor} / {beta} ({{ and }} are literal braces): no attribute, index, conversion
    # or format spec, which would reach Python's formatting of the value
    used = [(name, spec, conv) for _, name, spec, conv in fields if name is not None]
    if any(name not in ("mor", "beta") or spec or conv is not None for name, spec, conv in used):
        raise unknown
    if many and not used:
        raise FogsimInputError(f"-o {template}: several fog densities need a {{mor}} or {{beta}} "
                               "placeholder in the output name, e.g. foggy_{mor}.png")
    # {mor} is the visibility as the user stated it (at --contrast), so names round-trip
    return Path(template.format(beta=f"{fog.sigma_t_per_m:.6g}", mor=f"{fog.stated_visibility_m:.4g}"))


def add_depth_arguments(group) -> None:
    """The metric-depth options every command that reads an image's geometry shares:
    ``--depth``, ``--depth-scale``, ``--depth-key``, ``--depth-kind``, ``--disparity``."""
    group.add_argument("--depth", metavar="D", help="metric depth: .npy/.npz (metres), 16-bit PNG "
                       "with --depth-scale, .exr")
    group.add_argument("--depth-scale", type=positive_float("--depth-scale"), metavar="S",
                       help="metres per stored unit (required for 16-bit PNG/TIFF and integer "
                       "arrays: KITTI 0.00390625 = 1/256, millimetres 0.001; multiplies float depth)")
    group.add_argument("--depth-key", metavar="K", help="array name inside an .npz")
    group.add_argument("--depth-kind", choices=("z", "distance"), default="z",
                       help="z: planar depth along the optical axis (default; needs intrinsics); "
                       "distance: camera-to-point ray distance")
    group.add_argument("--disparity", metavar="P", help="Cityscapes 16-bit disparity PNG "
                       "(needs --camera with the baseline)")


def parse_rgb(text: str, option: str) -> list[float]:
    """``R,G,B`` (or one grey value) of a command-line option -> floats; one-line error otherwise."""
    try:
        vals = [float(v) for v in str(text).split(",")]
    except ValueError:
        raise FogsimInputError(f"{option} {text!r}: expected R,G,B numbers") from None
    if len(vals) not in (1, 3):
        raise FogsimInputError(f"{option} {text!r}: expected R,G,B (three numbers) or one grey value")
    return vals


_UNSET = object()


def apply_quick(parser: argparse.ArgumentParser, argv: Sequence[str] | None, args: argparse.Namespace,
                quick: dict) -> None:
    """A ``--quick`` preset: set ``quick``'s values on ``args`` for the options the command line
    ``argv`` does not give (a second parse into a namespace holding a sentinel for them: argparse
    sets a default only where the namespace lacks the attribute, so only given options replace
    the sentinel)."""
    given = parser.parse_args(argv, namespace=argparse.Namespace(**dict.fromkeys(quick, _UNSET)))
    for name, value in quick.items():
        if getattr(given, name) is _UNSET:
            setattr(args, name, value)


def report_after_commit(args: argparse.Namespace, line: str) -> None:
    """Print ``line`` (a record of an output the command wrote) once the call's outputs are
    committed (:func:`fogsim.cli.main._run` keeps ``args.after_commit``); at once where nothing
    defers it (a command run outside :func:`fogsim.cli.main.main`, or a dataset run whose frames
    commit as they go)."""
    pending = getattr(args, "after_commit", None)
    if pending is None:
        print(line)
    else:
        pending.append(line)
