"""A validated campaign: the config, resolved to what the engine and analysis need.

``load_config`` reads YAML (or takes a mapping), validates the schema, then checks meaning:
the scheme (codes, handedness, rank), tolerances against nominals, the sweep against the tilt
section, and the memory the run would need. Every problem is a one-line :class:`ConfigError`.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import ValidationError

from .._repr import compact
from ..analysis.acceptance import Tolerance, apply_rule, expand, limits
from ..analysis.attribution.priors import AngleDensity, TiltPrior, UnitPrior
from ..analysis.attribution.problem import InferenceProblem, SamplerSettings
from ..analysis.calibration import (
    CalibrationSetup,
    coverage_probability,
    levelling_moments,
    table_sources,
)
from ..analysis.estimator import build_estimator
from ..conformity import DecisionRule, prior_of
from ..engine.distributions import DISTRIBUTIONS, Distribution, Fixed
from ..engine.simulate import BLOCK, Noise, SimulationModel, TableErrors, Tilt, simulate
from ..errors import ConfigError, SchemeError
from ..model.sources import SOURCES
from ..parallel import resolve_workers
from ..physics.coefficients import COEFFICIENTS, GROUPS, UNITS, convert, group_of
from ..physics.ieee1293 import TERMS
from ..physics.model import CONVENTIONS
from ..physics.schemes import Scheme, build_scheme
from ..seeds import CALIBRATION, UNCERTAINTY_STREAM, generator, stream
from .loading import read_yaml, schema_error
from .schema import (
    DEFAULT_TILT_PRIOR_ARCSEC,
    DEFAULT_TURNTABLE_SPEC_ARCSEC,
    CampaignSpec,
    GuardSpec,
)

ANGLE_UNITS = {"arcsec": np.pi / 648000.0, "deg": np.pi / 180.0, "rad": 1.0}
#: Each writing command's folder and the config key that sets it (Campaign.folder).
FOLDER_KEYS = {
    "run": "output.dir",
    "calibrate": "output.calibration_dir",
    "infer": "output.attribution_dir",
    "design": "output.design_dir",
}
#: Bytes per sample of the per-sample table (3 + 36 float64 + 13 bool), on disk at most.
SAMPLE_BYTES = (3 + 36) * 8 + 13
#: Working memory per sample of a chunk (per-position outputs and temporaries), generous.
CHUNK_BYTES_PER_SAMPLE = 4096
#: Default inference.reference_sigma: this fraction of full scale (1 g), in config units.
REFERENCE_SIGMA = 1.0e-5


def _given(x: float | None) -> float:
    """A value the schema guarantees is set (one of a pair, validated)."""
    assert x is not None
    return x


def to_distribution(spec, scale: float = 1.0) -> Distribution:
    """Engine distribution from a config value (number or ``{dist: ...}``), times ``scale``."""
    if spec is None:
        return Fixed(0.0)
    if isinstance(spec, int | float):
        return Fixed(float(spec) * scale)
    params = spec.model_dump(exclude={"dist"})
    return DISTRIBUTIONS[spec.dist](**params).scaled(scale)


def _available_memory() -> int | None:
    """Available memory [bytes]: /proc/meminfo (Linux), psutil where installed, sysconf;
    None when nothing tells (the memory check is then skipped, never blocking a run).
    """
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        import psutil  # optional

        return int(psutil.virtual_memory().available)
    except Exception:  # noqa: BLE001 - absent or failing: try the next source
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def _gb(n: float) -> str:
    return f"{n / 1e9:.1f} GB"


@dataclass(frozen=True)
class Campaign:
    """A validated campaign config (frozen). Build it with :func:`load_config`.

    Attributes
    ----------
    spec : CampaignSpec
        The validated config.
    source : str
        The file it came from, or ``'<mapping>'``.
    source_sha256 : str
        SHA-256 of the file's bytes (of the canonical YAML for a mapping).
    """

    spec: CampaignSpec
    source: str = "<mapping>"
    source_sha256: str = ""
    overrides: dict = field(default_factory=dict)

    def __repr__(self) -> str:
        """One line: name, source, scheme and samples (the spec is in ``.spec``)."""
        mc = self.spec.monte_carlo
        return compact(
            "Campaign",
            self.spec.name,
            source=self.source,
            scheme=self.spec.scheme if isinstance(self.spec.scheme, str) else "custom",
            convention=self.spec.tilt.convention,
            samples=mc.samples,
        )

    # --- identity ------------------------------------------------------------------------

    @property
    def name(self) -> str:
        """The campaign's name (config ``name``)."""
        return self.spec.name

    def resolved(self) -> dict[str, Any]:
        """The config with every default filled in (what the run uses)."""
        data = self.spec.model_dump(mode="json", exclude_none=True)
        data["output"]["dir"] = str(self.output_dir)
        return data

    def resolved_yaml(self) -> str:
        """The validated config with every default filled in, as YAML."""
        return yaml.safe_dump(self.resolved(), sort_keys=False, allow_unicode=True)

    @property
    def sha256(self) -> str:
        """SHA-256 of the resolved config (canonical JSON): what the numbers depend on — the
        ``compute`` section is left out (the numbers are the same on any backend and workers).
        """
        data = self.resolved()
        data.pop("compute", None)
        canon = json.dumps(data, sort_keys=True, ensure_ascii=False)
        return hashlib.sha256(canon.encode()).hexdigest()

    @property
    def output_dir(self) -> Path:
        """``mcal run``'s output folder (config ``output.dir``, default ``reports/<name>``)."""
        return Path(self.spec.output.dir or f"reports/{self.spec.name}")

    def folder(self, command: str) -> Path:
        """The default output folder of ``command`` (run, calibrate, infer, design): the
        config's ``output.dir``, ``output.calibration_dir``, ``output.attribution_dir`` and
        ``output.design_dir``, by default ``reports/<name>`` and that with the suffixes
        ``-calibration``, ``-attribution`` and ``-design``.
        """
        out = self.spec.output
        own = {
            "run": (out.dir, ""),
            "calibrate": (out.calibration_dir, "-calibration"),
            "infer": (out.attribution_dir, "-attribution"),
            "design": (out.design_dir, "-design"),
        }
        given, suffix = own[command]
        return Path(given) if given else Path(f"{self.output_dir}{suffix}")

    @property
    def sample_table_bytes(self) -> int:
        """Disk the per-sample table of ``mcal run`` needs at most (0 when it is not kept):
        samples × sweep values × :data:`SAMPLE_BYTES`.
        """
        if not self.spec.output.samples:
            return 0
        mc = self.spec.monte_carlo
        n = mc.max_samples if mc.samples == "auto" else int(mc.samples)
        return n * len(self.sweep_values) * SAMPLE_BYTES

    def with_overrides(
        self,
        paths: dict | None = None,
        /,
        *,
        samples: int | None = None,
        seed: int | None = None,
        output_dir: str | None = None,
        keep_samples: bool | None = None,
    ) -> Campaign:
        """A copy with overrides applied and validated again (the same checks and messages
        as the file).

        Parameters
        ----------
        paths : dict, optional
            Config key paths and their new values, e.g. ``{"tilt.alpha": {"dist": "normal",
            "sigma": 5}, "noise.white": 0.02}``; a path may create a section the config does
            not have (``"decision.rule"``).
        samples, seed, output_dir, keep_samples
            The command line's overrides (``--samples``, ``--seed``, ``-o``, ``--no-samples``).
        """
        data = self.spec.model_dump(exclude_unset=False)
        over = dict(self.overrides)
        for path, value in (paths or {}).items():
            keys = str(path).split(".")
            node = data
            for i, key in enumerate(keys[:-1]):
                if node.get(key) is None:
                    node[key] = {}
                if not isinstance(node[key], dict):
                    where = ".".join(keys[: i + 1])
                    raise ConfigError(
                        f"override {path!r}: {where} is not a section (its value is "
                        f"{node[key]!r}); give the whole value for {where}"
                    )
                node = node[key]
            node[keys[-1]] = copy.deepcopy(value)
            over[str(path)] = value
        if keep_samples is not None:
            data["output"]["samples"] = keep_samples
            over["keep_samples"] = keep_samples
        if samples is not None:
            data["monte_carlo"]["samples"] = samples
            over["samples"] = samples
        if seed is not None:
            data["seed"] = seed
            over["seed"] = seed
        if output_dir is not None:
            data["output"]["dir"] = str(output_dir)
            over["output_dir"] = str(output_dir)
        return _validated(data, self.source, self.source_sha256, over)

    # --- resolution for the engine -------------------------------------------------------

    @cached_property
    def scheme(self) -> Scheme:
        """The position scheme (config ``scheme``)."""
        return build_scheme(self.spec.scheme)

    @property
    def form(self) -> str:
        """The coefficient form, 'output' or 'normalised' (config ``unit.form``)."""
        return self.spec.unit.form

    @cached_property
    def nominal(self) -> np.ndarray:
        """The unit's nominal coefficients [12] in the config's form."""
        u = self.spec.unit
        return np.array([*u.k0, *u.k1, *u.E.values()], dtype=float)

    @cached_property
    def tolerances(self) -> dict[str, Tolerance]:
        """Tolerance per coefficient, groups expanded."""
        raw = {
            k: Tolerance("abs", v.abs) if v.abs is not None else Tolerance("rel", _given(v.rel))
            for k, v in self.spec.tolerances.items()
            if not isinstance(v, str)  # tolerances.source is the specification's name
        }
        return expand(raw)

    @property
    def tolerance_source(self) -> str | None:
        """The specification the tolerances come from (``tolerances.source``), if stated."""
        source = self.spec.tolerances.get("source")
        return source if isinstance(source, str) else None

    @cached_property
    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper tolerance limits [12] (±inf where unchecked)."""
        return limits(self.nominal, self.tolerances)

    @cached_property
    def spread(self) -> tuple:
        """The spread distribution of each coefficient (None where it is fixed), [12]."""
        spread = self.spec.unit.spread
        out: list[Distribution | None] = [None] * 12
        for group, names in GROUPS.items():
            if group in spread:
                for n in names:
                    out[COEFFICIENTS.index(n)] = to_distribution(spread[group])
        for n, d in spread.items():
            if n in COEFFICIENTS:
                out[COEFFICIENTS.index(n)] = to_distribution(d)
        return tuple(out)

    @property
    def sweep_values(self) -> list[float | None]:
        """The sweep's values, or ``[None]`` without a sweep."""
        return list(self.spec.sweep.values) if self.spec.sweep else [None]

    def tilt(self, sweep_value: float | None = None) -> Tilt:
        """The engine's tilt [rad] for one sweep value (or the plain config)."""
        t = self.spec.tilt
        k = ANGLE_UNITS[t.unit]
        equal, alpha, beta, gamma = t.equal, t.alpha, t.beta, t.gamma
        if sweep_value is not None and self.spec.sweep is not None:
            angle = self.spec.sweep.angle
            if angle == "equal":
                equal = sweep_value
            else:
                alpha, beta, gamma = (
                    sweep_value if a == angle else v
                    for a, v in zip(("alpha", "beta", "gamma"), (alpha, beta, gamma), strict=True)
                )
        if equal is not None:
            d = to_distribution(equal, k)
            return Tilt(t.convention, d, d, d, equal=True)
        return Tilt(
            t.convention,
            to_distribution(alpha, k),
            to_distribution(beta, k),
            to_distribution(gamma, k),
        )

    def simulation_model(
        self, sweep_value: float | None = None, acceptance=None
    ) -> SimulationModel:
        """The engine model of one run; with an :class:`~mcal.analysis.acceptance.Acceptance`
        its samples are accepted against the rule's acceptance limits.
        """
        lower, upper = self.limits
        n = self.spec.noise
        extra = {}
        if acceptance is not None and acceptance.rule.guarded:
            extra = dict(
                accept_lower=acceptance.accept_lower,
                accept_upper=acceptance.accept_upper,
                outer_lower=acceptance.outer_lower,
                outer_upper=acceptance.outer_upper,
            )
        return SimulationModel(
            scheme=self.scheme,
            tilt=self.tilt(sweep_value),
            form=self.form,
            nominal=self.nominal,
            spread=self.spread,
            noise=Noise(n.white, n.quantization, n.bias_drift),
            lower=lower,
            upper=upper,
            path=self.spec.monte_carlo.path,
            table=self.table_errors,
            terms=self.model_terms,
            **extra,
        )

    @cached_property
    def model_terms(self) -> tuple:
        """The config's IEEE 1293 terms for the engine: (term, ((coefficient, value), ...))."""
        m = self.spec.model
        return tuple(
            (t, tuple((n, float(m.values.get(n, 0.0))) for n in TERMS[t].names())) for t in m.terms
        )

    @cached_property
    def table_errors(self) -> TableErrors:
        """The turntable and gravity sections as the engine's :class:`TableErrors` [rad]."""
        t, g = self.spec.turntable, self.spec.gravity
        k = ANGLE_UNITS["arcsec"]
        return TableErrors(
            setting=to_distribution(t.position_error, k),
            wobble=to_distribution(t.wobble, k),
            inner_middle=to_distribution(t.orthogonality.inner_middle, k),
            middle_outer=to_distribution(t.orthogonality.middle_outer, k),
            gravity_u=float(g.u / g.value),
        )

    # --- the decision rule -----------------------------------------------------------------

    @cached_property
    def decision_rule(self):
        """The config's ILAC-G8 decision rule (:class:`mcal.conformity.DecisionRule`)."""
        d = self.spec.decision
        g = d.guard
        if d.rule != "simple" and g is None:
            g = GuardSpec(r=1.0)  # the default guard band: w = 1·U
        w = None
        if g is not None and g.w is not None:
            w = tuple(self._per_coefficient(g.w, np.full(12, np.nan)))
            w = tuple(None if np.isnan(x) else float(x) for x in w)
        return DecisionRule(
            rule=d.rule,
            k=float(d.coverage_factor),
            r=None if g is None else g.r,
            w=w,
            consumer_risk=None if g is None else g.consumer_risk,
        )

    @property
    def priors(self) -> list:
        """The true-value distribution of each coefficient (:func:`mcal.conformity.prior_of`)
        for a risk-based guard band; None each otherwise (nothing else uses them, and
        scipy.stats need not be imported for a run).
        """
        if self.decision_rule.consumer_risk is None:
            return [None] * 12
        return [prior_of(self.nominal[i], self.spread[i]) for i in range(12)]

    def measurement_uncertainty(self, sweep_value: float | None = None, index: int = 0):
        """U [12] of each coefficient and its Monte Carlo s.e.: the standard deviation of the
        estimation error in this campaign's own simulation (noise, tilt, scheme), from
        ``decision.uncertainty_samples`` pilot calibrations on their own random stream.
        """
        n = self.spec.decision.uncertainty_samples
        res = simulate(
            self.simulation_model(sweep_value), n, self.spec.seed, UNCERTAINTY_STREAM + index
        )
        u = res.errors.std
        return u, u / np.sqrt(2.0 * max(n - 1, 1)), n

    def acceptance(self, sweep_value: float | None = None, index: int = 0):
        """The decision rule applied to this run's coefficients
        (:class:`~mcal.analysis.acceptance.Acceptance`).
        """
        u, u_se, n = self.measurement_uncertainty(sweep_value, index)
        lower, upper = self.limits
        priors = self.priors
        return apply_rule(
            self.decision_rule,
            u,
            u_se,
            n,
            lower,
            upper,
            priors,
            where=f"config error in {self.source}: decision",
        )

    # --- inference -----------------------------------------------------------------------

    def _per_coefficient(self, mapping: dict, default: np.ndarray) -> np.ndarray:
        out = np.array(default, dtype=float)
        for group, names in GROUPS.items():
            if group in mapping:
                for n in names:
                    out[COEFFICIENTS.index(n)] = mapping[group]
        for n, v in mapping.items():
            if n in COEFFICIENTS:
                out[COEFFICIENTS.index(n)] = v
        return out

    def _reference_sigma_default(self, ref: np.ndarray) -> np.ndarray:
        """1e-5 of full scale (1 g) per coefficient, in the config's units: relative to |k1|
        for every output-form coefficient (k0 in output units, k1 and E in output/g) and for
        k1 in the normalised form; 1e-5 g and 1e-5 rad for K0 and e.
        """
        k1 = np.abs(ref[3:6])
        per_acc = np.r_[k1, k1, k1[[0, 0, 1, 1, 2, 2]]]  # accelerometer of each coefficient
        if self.form == "output":
            return REFERENCE_SIGMA * per_acc
        out = np.full(12, REFERENCE_SIGMA)
        out[3:6] = REFERENCE_SIGMA * k1
        return out

    def _change_scales(self, inf, ref, half, ref_sigma, where: str):
        """(change_low, change_range) [12] of the log-uniform change prior (config form):
        defaults a tenth of the tolerance half-width and the whole 1 g response.
        """
        k1 = np.abs(ref[3:6])
        per_acc = np.r_[k1, k1, k1[[0, 0, 1, 1, 2, 2]]]  # |k1| of each coefficient's accelerometer
        if self.form == "output":
            range_default = per_acc
        else:
            range_default = np.ones(12)
            range_default[3:6] = k1
        low = self._per_coefficient(
            inf.change_low or {}, np.where(np.isfinite(half), half / 10, 10 * ref_sigma)
        )
        high = self._per_coefficient(inf.change_range or {}, range_default)
        bad = [n for n, a, b in zip(COEFFICIENTS, low, high, strict=True) if not a < b]
        if bad:
            j = COEFFICIENTS.index(bad[0])
            raise ConfigError(
                f"{where}.change_low: {bad[0]} = {low[j]:g} is not below its change_range "
                f"{high[j]:g}; the log-uniform change prior runs from change_low up to "
                "change_range (defaults: a tenth of the tolerance half-width, the whole 1 g "
                "response)"
            )
        return low, high

    def inference_problem(self, with_acceptance: bool = True):
        """The ``inference`` section resolved to a frozen
        :class:`~mcal.analysis.attribution.problem.InferenceProblem` (config form; angles in
        arcsec), with the decision rule applied (u from a pilot simulation of this campaign;
        skipped with ``with_acceptance=False``, as by ``check``).
        """
        inf = self.spec.inference
        where = f"config error in {self.source}: inference"
        ref = self.nominal.copy()
        r = inf.reference
        if r.k0 is not None:
            ref[0:3] = r.k0
        if r.k1 is not None:
            ref[3:6] = r.k1
        if r.E is not None:
            ref[6:12] = r.E.values()
        ref_sigma = self._per_coefficient(
            inf.reference_sigma or {}, self._reference_sigma_default(ref)
        )
        lower, upper = self.limits
        half = np.where(np.isfinite(upper - lower), (upper - lower) / 2, np.nan)
        default_changed = np.where(np.isfinite(half), half, 100.0 * ref_sigma)
        changed = self._per_coefficient(inf.changed_sigma or {}, default_changed)
        bad = [n for n, a, b in zip(COEFFICIENTS, changed, ref_sigma, strict=True) if a <= b]
        if bad:
            j = COEFFICIENTS.index(bad[0])
            raise ConfigError(
                f"{where}.changed_sigma: {bad[0]} = {changed[j]:g} is not above its "
                f"reference_sigma {ref_sigma[j]:g}; a changed coefficient must be allowed to "
                "move further than an unchanged one (the default is the tolerance half-width)"
            )
        change_low, change_high = self._change_scales(inf, ref, half, ref_sigma, where)
        # A value the config gives is in tilt.unit; the defaults are angles, not numbers:
        # ±7200″ (2°) and 10″ whatever tilt.unit is (DEFAULT_TILT_PRIOR_ARCSEC).
        to_arcsec = ANGLE_UNITS[self.spec.tilt.unit] / ANGLE_UNITS["arcsec"]
        given = inf.model_fields_set
        spec = (
            float(inf.turntable_spec * to_arcsec)
            if "turntable_spec" in given
            else DEFAULT_TURNTABLE_SPEC_ARCSEC
        )
        tp = inf.tilt_prior
        if "tilt_prior" not in given:
            specs: list = [None, None, None]
        elif hasattr(tp, "alpha"):
            specs = [getattr(tp, a) for a in ("alpha", "beta", "gamma")]
        else:
            specs = [tp, tp, tp]
        angles = []
        for a, d in zip(("alpha", "beta", "gamma"), specs, strict=True):
            low, high = (
                (-DEFAULT_TILT_PRIOR_ARCSEC, DEFAULT_TILT_PRIOR_ARCSEC)
                if d is None
                else (d.low * to_arcsec, d.high * to_arcsec)
            )
            if not low < -spec < spec < high:
                key = "tilt_prior" + (f".{a}" if hasattr(tp, "alpha") else "")
                raise ConfigError(
                    f"{where}.{key}: [{low:g}, {high:g}] arcsec is not wider than the levelling "
                    f"spec ±{spec:g} arcsec (turntable_spec); the tilt prior must reach beyond "
                    "the spec on both sides"
                )
            angles.append(AngleDensity(spec, low, high, inf.beyond_spec_prior))

        free = CONVENTIONS[self.spec.tilt.convention].free_angles
        tilt_angles = [a if k in free else None for k, a in enumerate(angles)]  # fixed at 0
        method = inf.method
        if method == "auto":
            method = "full" if inf.spread_shape == "uniform" else "closed-form"
        if inf.spread_shape == "uniform" and method == "closed-form":
            raise ConfigError(
                f"{where}.method = closed-form needs Gaussian coefficient priors; "
                "spread_shape: uniform needs method full (or auto)"
            )
        if isinstance(inf.pool_by, list) and method == "full":
            raise ConfigError(
                f"{where}.pool_by: pooling units needs method closed-form (Gaussian coefficient "
                "priors); the full-dimensional path fits one unit at a time"
            )
        if inf.shared_tilt and method == "full":
            raise ConfigError(
                f"{where}.shared_tilt: a shared tilt needs method closed-form (Gaussian "
                "coefficient priors); the full-dimensional path fits one unit at a time"
            )
        descriptions = tuple(
            self.tolerances[n].describe(UNITS[self.form][group_of(n)], group_of(n))
            if n in self.tolerances
            else None
            for n in COEFFICIENTS
        )
        return InferenceProblem(
            scheme=self.scheme,
            convention=self.spec.tilt.convention,
            noise=self.simulation_model().noise,
            form=self.form,
            lower=lower,
            upper=upper,
            tolerances=descriptions,
            unit=UnitPrior(
                self.form,
                ref,
                ref_sigma,
                changed,
                np.full(12, inf.p_change),
                slab=inf.change_prior,
                change_low=change_low,
                change_range=change_high,
            ),
            tilt=TiltPrior(tuple(tilt_angles), float(inf.prior_beyond_spec)),
            threshold=float(inf.threshold),
            credible=float(inf.credible),
            method=method,
            shape=inf.spread_shape,
            shared_tilt=bool(inf.shared_tilt),
            pool_by=(
                tuple(inf.pool_by)
                if isinstance(inf.pool_by, list)
                else ("auto" if inf.pool_by == "auto" and not inf.shared_tilt else ())
            ),
            seed=int(self.spec.seed),
            sampler=SamplerSettings(
                walkers=int(inf.walkers),
                steps=int(inf.steps),
                max_steps=int(inf.max_steps),
                importance_samples=int(inf.importance_samples),
                workers=resolve_workers(inf.workers),
                kernel=self.spec.compute.kernel,
                sampler=inf.sampler,
            ),
            name=self.name,
            description=self.spec.description,
            config_sha256=self.sha256,
            acceptance=self.acceptance() if with_acceptance else None,
            table=self.table_sources,
        )

    # --- calibration from raw outputs -----------------------------------------------------

    def calibration_setup(self):
        """What ``mcal calibrate`` needs from this campaign
        (:class:`~mcal.analysis.calibration.CalibrationSetup`): the noise model, the tilt
        section's moments for the levelling term (own random stream), the coverage probability
        of the configured k, the estimator with the IEEE 1293 terms of ``model.terms``.

        Raises
        ------
        ConfigError
            A term of ``model.terms`` the scheme does not identify (one line naming it, what
            it goes into and a scheme that separates them).
        """
        cal = self.spec.calibration
        tilt = self.tilt(None)
        rng = generator(stream(self.spec.seed, CALIBRATION, 0))
        n = cal.levelling_samples
        a = tilt.alpha.sample(rng, n)
        if tilt.equal:
            angles = np.stack([a, a, a])
        else:
            angles = np.stack([a, tilt.beta.sample(rng, n), tilt.gamma.sample(rng, n)])
        mean, second = levelling_moments(self.scheme, tilt.convention, angles)
        noise = self.spec.noise
        return CalibrationSetup(
            scheme=self.scheme,
            convention=tilt.convention,
            form=self.form,
            noise_white=float(np.hypot(noise.white, noise.quantization / np.sqrt(12.0))),
            bias_drift=float(noise.bias_drift),
            noise_choice=cal.noise,
            tilt_choice=cal.tilt,
            tilt_mean=mean,
            tilt_second=second,
            tilt_draws=n,
            nominal_out=convert(self.nominal, self.form, "output"),
            coverage=coverage_probability(float(self.spec.decision.coverage_factor)),
            outlier_limit=float(cal.outlier_limit),
            p_invalid=float(self.spec.checks.p_invalid),
            table=self.table_sources,
            estimator=build_estimator(
                self.scheme, self.spec.model.terms, drift=cal.drift == "correct"
            ),
            drift_estimator=build_estimator(self.scheme, self.spec.model.terms, drift=True)
            if cal.drift == "estimate"
            else None,
        )

    @cached_property
    def table_sources(self) -> tuple:
        """The configured turntable and gravity sources as
        :class:`~mcal.analysis.calibration.ForceSource` moments, each from
        ``calibration.levelling_samples`` draws of it alone on its own stream: the Type B
        terms of ``mcal calibrate`` and the covariance ``mcal infer`` marginalises.
        """
        seed = self.spec.seed
        return tuple(
            table_sources(
                self.scheme,
                self.spec.tilt.convention,
                self.table_errors,
                self.spec.calibration.levelling_samples,
                lambda name: generator(
                    stream(seed, CALIBRATION, 1, int(SOURCES[name].calibration_stream or 0))
                ),
            )
        )

    # --- meaning checks ------------------------------------------------------------------

    def check(self, available: int | None = None) -> None:
        """Checks that need more than the schema; raises :class:`ConfigError`."""
        try:
            _ = self.scheme  # builds and checks it (codes, handedness, rank)
        except SchemeError as e:
            raise ConfigError(f"config error in {self.source}: scheme: {e}") from None
        try:
            _ = self.limits  # relative tolerances need nonzero nominals
        except ConfigError as e:
            raise ConfigError(f"config error in {self.source}: {e}") from None
        sweep, tilt = self.spec.sweep, self.spec.tilt
        if sweep is not None:
            separate = [a for a in ("alpha", "beta", "gamma") if getattr(tilt, a) is not None]
            if sweep.angle == "equal" and separate:
                raise ConfigError(
                    f"config error in {self.source}: sweep.tilt sets α = β = γ but tilt gives "
                    f"{', '.join(separate)}; name the swept angle "
                    "(sweep: {tilt: {angle: alpha, values: [...]}}) or use tilt.equal"
                )
            if sweep.angle != "equal" and tilt.equal is not None:
                raise ConfigError(
                    f"config error in {self.source}: sweep.tilt.angle = {sweep.angle} but tilt "
                    "gives equal (α = β = γ); sweep the angle 'equal' or give alpha/beta/gamma"
                )
        self._check_folders()
        memory = available if available is not None else _available_memory()
        if memory is not None:
            self._check_memory(memory)
        rule = self.decision_rule
        if rule.w is not None:
            lower, upper = self.limits
            for i, n in enumerate(COEFFICIENTS):
                half = 0.5 * (upper[i] - lower[i])
                if rule.w[i] is not None and np.isfinite(half) and rule.w[i] >= half:
                    raise ConfigError(
                        f"config error in {self.source}: decision.guard.w: {n} = {rule.w[i]:g} "
                        f"leaves no acceptance interval (tolerance half-width {half:g}); the "
                        "guard band must be below it"
                    )
        self.inference_problem(with_acceptance=False)  # the inference section's meaning

    def _check_folders(self) -> None:
        """Each command's folder is its own (two commands in one folder: one line)."""
        seen: dict[Path, str] = {}
        for command, key in FOLDER_KEYS.items():
            folder = Path(os.path.normpath(self.folder(command)))
            if folder in seen:
                raise ConfigError(
                    f"config error in {self.source}: {key} and {seen[folder]} are both "
                    f"{str(folder)!r} (given or by default); each command needs a folder of its "
                    "own: set one of them to another folder"
                )
            seen[folder] = key

    def _check_memory(self, available: int) -> None:
        mc = self.spec.monte_carlo
        # The engine works in whole blocks: a chunk is rounded down to them, at least one.
        chunk = max(BLOCK, mc.chunk // BLOCK * BLOCK)
        n_samples = mc.max_samples if mc.samples == "auto" else int(mc.samples)
        chunk_need = min(chunk, n_samples) * CHUNK_BYTES_PER_SAMPLE
        if chunk_need > 0.5 * available:
            raise ConfigError(
                f"config error in {self.source}: monte_carlo.chunk = {mc.chunk}: a chunk needs "
                f"about {_gb(chunk_need)} but {_gb(available)} is available; use a chunk of at "
                f"most {int(0.5 * available / CHUNK_BYTES_PER_SAMPLE)}"
            )


def _validated(data: dict, source: str, sha: str, overrides: dict | None = None) -> Campaign:
    try:
        spec = CampaignSpec.model_validate(data)
    except ValidationError as e:
        raise schema_error(source, e) from None
    campaign = Campaign(spec=spec, source=source, source_sha256=sha, overrides=overrides or {})
    campaign.check()
    return campaign


def load_config(path_or_mapping: str | os.PathLike | dict) -> Campaign:
    """Load and validate a campaign config.

    Parameters
    ----------
    path_or_mapping : str, PathLike or dict
        A YAML file, or the same content as a mapping.

    Returns
    -------
    Campaign

    Raises
    ------
    ConfigError
        With a one-line message naming the key path, the bad value and what is allowed.
    """
    if isinstance(path_or_mapping, dict):
        data = copy.deepcopy(path_or_mapping)
        text = yaml.safe_dump(data, sort_keys=True, allow_unicode=True)
        return _validated(data, "<mapping>", hashlib.sha256(text.encode()).hexdigest())
    data, text = read_yaml(Path(path_or_mapping))
    sha = hashlib.sha256(text.encode("utf-8")).hexdigest()
    return _validated(data, str(path_or_mapping), sha)
