"""The sources of the measurement, each declared once: the registry every command reads.

A :class:`Source` says where it is configured, what the reports call it, which random stream
it owns, when a resolved engine model holds it, how each command treats it and — for a
source that moves the positions' specific forces (the turntable's errors, the local
gravity) — how one calibration's worth of it is drawn. The engine draws such a source with
that function on both paths (:mod:`mcal.engine.simulate`), ``mcal calibrate`` makes its
Type B term from draws of it alone made by the same function
(:func:`mcal.analysis.calibration.table_sources`), and ``mcal infer`` marginalises the same
draws' second moment (:func:`mcal.analysis.attribution.likelihood.table_covariance`); the
budget and the design loop over :data:`SOURCES` for their one-source runs and labels.

The five commands and what they do with a source are the keys of :attr:`Source.treatment`;
a command whose entry is None cannot honour the source, and :func:`require_honoured` makes
that a one-line error before any work (never a silent drop). docs/development.md shows a new
source added as one registration.

Angles are in rad, the gravity scale is g_true / g_stated.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import RegistryError
from ..physics.coefficients import STANDARD_GRAVITY
from ..physics.turntable import ARCSEC, TableDraws
from .registry import Registry

#: The commands a source must declare a treatment for.
COMMANDS = ("run", "budget", "design", "calibrate", "infer")
#: Random-stream tags of the budget's one-source runs: 'bud' + the source's index.
TAG_BASE = 0x62756400


def absent(d) -> bool:
    """Whether an engine distribution is absent.

    Parameters
    ----------
    d : Distribution or None
        An engine distribution.

    Returns
    -------
    bool
        True for None or a distribution fixed at 0.
    """
    return d is None or (d.is_fixed and d.value == 0)


@dataclass(frozen=True)
class References:
    """The laboratory's identification of the standards a force source rests on: what its
    :attr:`Source.reference` words are made of (``mcal calibrate`` builds it from the lab,
    turntable and gravity sections).

    Attributes
    ----------
    turntable : str | None
        The turntable's identification (lab.turntable).
    certificate : str | None
        The turntable's own calibration certificate (turntable.certificate).
    errors : Any
        The resolved turntable and gravity sections,
        :class:`~mcal.engine.simulate.TableErrors` [rad].
    gravity : float
        The stated g [m/s²] (gravity.value).
    gravity_u : float
        Its standard uncertainty [m/s²] (gravity.u).
    gravity_source : str | None
        Where it comes from (gravity.source).
    """

    turntable: str | None = None
    certificate: str | None = None
    errors: Any = None
    gravity: float = STANDARD_GRAVITY
    gravity_u: float = 0.0
    gravity_source: str | None = None

    def table(self) -> str:
        """The table and its certificate ("turntable T-01, calibration certificate TT-0142")."""
        return (
            f"turntable {self.turntable or 'not identified (lab.turntable)'}, calibration "
            f"certificate {self.certificate or 'not stated (turntable.certificate)'}"
        )


def angle_words(d) -> str:
    """An angle distribution in arcsec, for a reference standard's words.

    Parameters
    ----------
    d : Distribution
        An angle distribution [rad].

    Returns
    -------
    str
        "u = 30″" (with its mean when it has one), or "5″ (fixed)".
    """
    mean, sd = (0.0, 0.0) if d is None else d.moments()
    if sd == 0:
        return f"{mean / ARCSEC:.3g}″ (fixed)"
    return f"u = {sd / ARCSEC:.3g}″" + (f", mean {mean / ARCSEC:.3g}″" if mean else "")


@dataclass(frozen=True)
class Source:
    """One source of the measurement (an error source or a term of the unit's model).

    Attributes
    ----------
    name : str
        Its name in the budget, the engine's common-random-number sets and budget.json.
    label : str
        Its words in reports ("axis wobble").
    config : str
        Where it is configured (dotted config key).
    tag : int
        Its random-stream tag in the budget's one-source runs (common random numbers).
    kind : {'tilt', 'unit', 'noise', 'table', 'term'}
    present : callable(SimulationModel) -> bool
        Whether a resolved engine model holds it.
    treatment : dict
        Command ('run', 'budget', 'design', 'calibrate', 'infer') -> how that command treats
        it, in words; None where the command cannot honour it.
    draw : callable(TableErrors, Generator, P, n) -> TableDraws, optional
        A force source's draws for n calibrations of P positions from its own generator.
    short : str, optional
        A force source's short label in ``mcal calibrate``'s budget.
    budget_words : str, optional
        A force source's words in ``mcal calibrate``'s budget.
    calibration_stream : int, optional
        A force source's stream index in ``mcal calibrate``'s draws (and its budget order).
    on_table : callable(TableErrors) -> bool, optional
        A force source's presence in the resolved turntable and gravity sections (its
        ``present`` is this of the model's ``table``).
    gum_inputs : callable(TableErrors, P) -> list of (mean, sd), optional
        A force source's scalar inputs for the budget's GUM (law of propagation), with their
        expectations and standard uncertainties.
    gum_draws : callable(X[k, n], P, n) -> TableDraws, optional
        The same inputs, given as columns, as the source's draws (the GUM's sensitivities
        are central differences of the engine's own forward model in them).
    reference : callable(References) -> str, optional
        A force source's reference standard in words ("turntable T-01, certificate TT-0142:
        angle-setting error u = 30″"), for ``mcal calibrate``'s budget line and the
        certificate's traceability statement.
    """

    name: str
    label: str
    config: str
    tag: int
    kind: str
    present: Callable[[Any], bool]
    treatment: dict = field(default_factory=dict)
    draw: Callable[[Any, np.random.Generator, int, int], TableDraws] | None = None
    short: str | None = None
    budget_words: str | None = None
    calibration_stream: int | None = None
    on_table: Callable[[Any], bool] | None = None
    gum_inputs: Callable[[Any, int], list] | None = None
    gum_draws: Callable[[np.ndarray, int, int], TableDraws] | None = None
    reference: Callable[[References], str] | None = None

    def __post_init__(self):
        """Refuse an entry that leaves a command's treatment or a force source's hooks out."""
        missing = [c for c in COMMANDS if c not in self.treatment]
        if missing:
            raise RegistryError(
                f"source {self.name!r} declares no treatment for {', '.join(missing)}: "
                "give each command's treatment in words, or None where it cannot honour it"
            )
        hooks = (
            self.draw,
            self.calibration_stream,
            self.on_table,
            self.gum_inputs,
            self.gum_draws,
            self.reference,
        )
        if self.kind == "table" and None in hooks:
            raise RegistryError(
                f"force source {self.name!r} needs draw, calibration_stream, on_table, "
                "gum_inputs, gum_draws and reference"
            )

    def __repr__(self) -> str:
        """Its name and config key."""
        return f"Source({self.name!r}, {self.config})"


def _angle(k: int):
    def present(model) -> bool:
        t = model.tilt
        if t.equal and k > 0:
            return False
        return not absent((t.alpha, t.beta, t.gamma)[k])

    return present


def _setting(errors, rng, P: int, n: int) -> TableDraws:
    return TableDraws(setting=errors.setting.sample(rng, P * 3 * n).reshape(P, 3, n))


def _wobble(errors, rng, P: int, n: int) -> TableDraws:
    return TableDraws(wobble=errors.wobble.sample(rng, P * 2 * n).reshape(P, 2, n))


def _orthogonality(errors, rng, P: int, n: int) -> TableDraws:
    # middle-outer first, then inner-middle, from one generator (a fixed value draws nothing)
    mo = errors.middle_outer.sample(rng, n) if errors.middle_outer else np.zeros(n)
    im = errors.inner_middle.sample(rng, n) if errors.inner_middle else np.zeros(n)
    return TableDraws(orthogonality=np.stack([mo, im]))


def _gravity(errors, rng, P: int, n: int) -> TableDraws:
    return TableDraws(gravity_scale=1.0 + errors.gravity_u * rng.standard_normal(n))


def _m(d) -> tuple[float, float]:
    return (0.0, 0.0) if d is None else d.moments()


_TILT = {
    "run": "drawn per calibration (tilt section)",
    "budget": "one-source run",
    "design": "uniform on ± the spec under study",
    "calibrate": "estimated from the outputs, or a levelling Type B term (calibration.tilt)",
    "infer": "a parameter of the likelihood (the tilt's posterior)",
}
_NOISE = {
    "run": "drawn per position",
    "budget": "one-source run",
    "design": "drawn per position",
    "calibrate": "Type A (the noise model, calibration.noise)",
    "infer": "the data covariance (the noise model)",
}
_TABLE = {
    "run": "drawn per calibration (physics.turntable)",
    "budget": "one-source run",
    "design": "drawn per calibration (physics.turntable)",
    "calibrate": "Type B: its force image's second moment through the unit's response",
    "infer": "marginalised: its covariance added to each accelerometer's data",
}


def force_source(
    name: str,
    label: str,
    config: str,
    tag: int,
    on_table: Callable[[Any], bool],
    draw: Callable[[Any, np.random.Generator, int, int], TableDraws],
    short: str,
    budget_words: str,
    calibration_stream: int,
    gum_inputs: Callable[[Any, int], list],
    gum_draws: Callable[[np.ndarray, int, int], TableDraws],
    reference: Callable[[References], str],
    treatment: dict | None = None,
) -> Source:
    """A source that moves the positions' specific forces (kind
    ``'table'``): present where ``on_table(model.table)``, drawn by ``draw``, treated as the
    turntable's errors are unless ``treatment`` says otherwise. The arguments are the
    :class:`Source` attributes of the same names.

    Parameters
    ----------
    name, label, config : str
        Its name, words and config key.
    tag : int
        Its random-stream tag.
    on_table : callable
        Its presence in the resolved turntable and gravity sections.
    draw : callable
        Its draws ``draw(errors, rng, P, n)``.
    short, budget_words : str
        Its labels in ``mcal calibrate``'s budget.
    calibration_stream : int
        Its stream index in ``mcal calibrate``'s draws.
    gum_inputs, gum_draws : callable
        Its scalar inputs for the budget's GUM, and those inputs as draws.
    reference : callable
        Its reference standard in words.
    treatment : dict, optional
        Per command, how it treats the source (default: as the turntable's errors).

    Returns
    -------
    Source
    """
    return Source(
        name,
        label,
        config,
        tag,
        "table",
        lambda m: on_table(m.table),
        dict(_TABLE if treatment is None else treatment),
        draw,
        short,
        budget_words,
        calibration_stream,
        on_table,
        gum_inputs,
        gum_draws,
        reference,
    )


def _gravity_reference(r: References) -> str:
    source = r.gravity_source or "source not stated (gravity.source)"
    return f"local gravity g = {r.gravity:.6g} m/s², u = {r.gravity_u:.2g} m/s², from {source}"


def _builtin() -> list[Source]:
    """The built-in sources in registry order: the tilt, the unit, the noise, the turntable
    and gravity; each with its random-stream tag.
    """
    names = ("alpha", "beta", "gamma", "spread", "white", "quantization", "bias_drift") + (
        "position_error",
        "wobble",
        "orthogonality",
        "gravity",
    )
    tag = {name: TAG_BASE + k for k, name in enumerate(names)}
    return _tilt_unit_noise(tag) + _forces(tag)


def _tilt_unit_noise(tag: dict[str, int]) -> list[Source]:
    """The tilt angles, the lot's spread and the output noise."""
    return [
        Source("alpha", "tilt α", "tilt.alpha", tag["alpha"], "tilt", _angle(0), _TILT),
        Source("beta", "tilt β", "tilt.beta", tag["beta"], "tilt", _angle(1), _TILT),
        Source("gamma", "tilt γ", "tilt.gamma", tag["gamma"], "tilt", _angle(2), _TILT),
        Source(
            "spread",
            "coefficient spread",
            "unit (bias, scale_factor, misalignment)",
            tag["spread"],
            "unit",
            lambda m: any(not absent(s) for s in m.spread),
            {
                "run": "the true coefficients drawn per calibration",
                "budget": "one-source run",
                "design": "the lot's true coefficients",
                "calibrate": "the measurand (estimated)",
                "infer": "a parameter: each coefficient unchanged or changed (spike and slab)",
            },
        ),
        Source(
            "white",
            "white noise",
            "noise.white",
            tag["white"],
            "noise",
            lambda m: m.noise.white > 0,
            _NOISE,
        ),
        Source(
            "quantization",
            "quantisation",
            "noise.quantization",
            tag["quantization"],
            "noise",
            lambda m: m.noise.quantization > 0,
            _NOISE,
        ),
        Source(
            "bias_drift",
            "bias drift",
            "noise.bias_drift",
            tag["bias_drift"],
            "noise",
            lambda m: m.noise.bias_drift > 0,
            _NOISE,
        ),
    ]


def _forces(tag: dict[str, int]) -> list[Source]:
    """The turntable's and gravity's sources: they act on the specific forces."""
    return [
        force_source(
            "position_error",
            "position setting error",
            "turntable.position_error",
            tag["position_error"],
            lambda t: not absent(t.setting),
            _setting,
            "table: set",
            "turntable angle-setting errors (turntable.position_error)",
            0,
            lambda t, P: [_m(t.setting)] * (3 * P),
            lambda X, P, n: TableDraws(setting=X.reshape(P, 3, n)),
            lambda r: f"{r.table()}: angle-setting error {angle_words(r.errors.setting)}",
        ),
        force_source(
            "wobble",
            "axis wobble",
            "turntable.wobble",
            tag["wobble"],
            lambda t: not absent(t.wobble),
            _wobble,
            "table: wobble",
            "turntable wobble (turntable.wobble)",
            2,
            lambda t, P: [_m(t.wobble)] * (2 * P),
            lambda X, P, n: TableDraws(wobble=X.reshape(P, 2, n)),
            lambda r: f"{r.table()}: axis wobble {angle_words(r.errors.wobble)}",
        ),
        force_source(
            "orthogonality",
            "axis non-orthogonality",
            "turntable.orthogonality",
            tag["orthogonality"],
            lambda t: not (absent(t.inner_middle) and absent(t.middle_outer)),
            _orthogonality,
            "table: ortho",
            "turntable non-orthogonality (turntable.orthogonality)",
            1,
            lambda t, P: [_m(t.middle_outer), _m(t.inner_middle)],
            lambda X, P, n: TableDraws(orthogonality=X),
            lambda r: (
                f"{r.table()}: non-orthogonality inner-middle "
                f"{angle_words(r.errors.inner_middle)}, middle-outer "
                f"{angle_words(r.errors.middle_outer)}"
            ),
        ),
        force_source(
            "gravity",
            "local gravity",
            "gravity.u",
            tag["gravity"],
            lambda t: t.gravity_u > 0,
            _gravity,
            "gravity",
            "local gravity, u(g) (gravity.u)",
            3,
            lambda t, P: [(1.0, t.gravity_u)],
            lambda X, P, n: TableDraws(gravity_scale=X[0]),
            _gravity_reference,
        ),
    ]


#: The IEEE 1293 terms (mcal.physics.ieee1293.TERMS), one source each.
TERM_NAMES = ("K2", "K3", "Koq", "cross_coupling")
_TERM = {
    "run": "simulated in the outputs; the linear fit leaves its bias (docs/model.md)",
    "budget": "one-source run: the bias of leaving it out of the fit",
    "design": "simulated in the outputs of every scheme",
    "calibrate": "fitted with the coefficients where the scheme identifies it (else refused)",
    "infer": None,
}


def _term(name: str, tag: int) -> Source:
    return Source(
        name,
        f"unmodelled {name.replace('_', '-')}",
        "model.terms",
        tag,
        "term",
        lambda m: any(t == name for t, _ in m.terms),
        _TERM,
    )


#: The registry: name -> :class:`Source`, in the budget's order.
SOURCES: Registry[Source] = Registry(
    "source",
    (
        (s.name, s)
        for s in [
            *_builtin(),
            *(
                _term(t, TAG_BASE + 0x20 + k)
                for k, t in enumerate(("K2", "K3", "Koq", "cross_coupling"))
            ),
        ]
    ),
)


def register(source: Source) -> Source:
    """Register a new source (one call: every command then loops over it).

    Parameters
    ----------
    source : Source
        The source.

    Returns
    -------
    Source
        ``source``.

    Raises
    ------
    RegistryError
        A name registered twice (one line naming it).
    """
    tags = {s.tag: s.name for s in SOURCES.values()}
    if source.tag in tags:
        raise RegistryError(
            f"source {source.name!r}: stream tag {source.tag:#x} is already {tags[source.tag]!r}'s"
        )
    return SOURCES.register(source.name, source)


def force_sources() -> list[Source]:
    """The sources that move the positions' specific forces, in ``mcal calibrate``'s order."""
    table = [s for s in SOURCES.values() if s.kind == "table"]
    return sorted(table, key=lambda s: int(s.calibration_stream or 0))


def present(model) -> list[Source]:
    """The sources a resolved engine model holds.

    Parameters
    ----------
    model : SimulationModel
        The engine model.

    Returns
    -------
    list of Source
        In registry order.
    """
    return [s for s in SOURCES.values() if s.present(model)]


def force_draws(errors, P: int, n: int, rng_of) -> dict[str, TableDraws]:
    """Each force source present drawn for n calibrations of P positions.

    Parameters
    ----------
    errors : TableErrors
        The resolved turntable and gravity sections.
    P : int
        Positions.
    n : int
        Calibrations.
    rng_of : callable
        ``rng_of(name)``: the source's generator.

    Returns
    -------
    dict of str to TableDraws
        Keys in ``mcal calibrate``'s order.
    """
    out = {}
    for s in force_sources():
        assert s.draw is not None and s.on_table is not None  # a force source has both
        if s.on_table(errors):
            out[s.name] = s.draw(errors, rng_of(s.name), P, n)
    return out


def require_honoured(command: str, model) -> None:
    """Refuse a model holding a source a command cannot honour.

    Parameters
    ----------
    command : str
        ``'run'``, ``'budget'``, ``'design'``, ``'calibrate'`` or ``'infer'``.
    model : SimulationModel
        The resolved engine model.

    Raises
    ------
    RegistryError
        One line naming the source, its config key and that the command cannot honour it.
    """
    for s in present(model):
        if s.treatment.get(command) is None:
            raise RegistryError(
                f"mcal {command} cannot honour the configured source {s.name!r} ({s.config}): "
                f"remove it from the config, or use a command that models it"
            )


__all__ = [
    "COMMANDS",
    "SOURCES",
    "References",
    "Source",
    "absent",
    "angle_words",
    "force_draws",
    "force_source",
    "force_sources",
    "present",
    "register",
    "require_honoured",
]
