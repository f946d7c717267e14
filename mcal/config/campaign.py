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
from ..analysis.acceptance import Tolerance, expand, limits
from ..conformity import DecisionRule, prior_of
from ..engine.distributions import DISTRIBUTIONS, Distribution, Fixed
from ..engine.simulate import BLOCK, Noise, SimulationModel, TableErrors, Tilt
from ..errors import ConfigError, SchemeError
from ..physics.coefficients import COEFFICIENTS, GROUPS
from ..physics.ieee1293 import TERMS
from ..physics.schemes import Scheme, build_scheme
from .inference import ANGLE_UNITS, inference_problem, per_coefficient
from .loading import read_yaml, schema_error
from .schema import (
    CampaignSpec,
    GuardSpec,
)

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


def _given(x: float | None) -> float:
    """A value the schema guarantees is set (one of a pair, validated)."""
    assert x is not None
    return x


def to_distribution(spec, scale: float = 1.0) -> Distribution:
    """The engine distribution of a config value.

    Parameters
    ----------
    spec : float or distribution spec
        A number (fixed) or a ``{dist: ...}`` spec.
    scale : float
        Multiplies it (a unit conversion: arcsec to rad).

    Returns
    -------
    Distribution
    """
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
            w = tuple(per_coefficient(g.w, np.full(12, np.nan)))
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

    # --- what the other layers resolve from it ------------------------------------------
    # The inference problem (:func:`.inference.inference_problem`), the calibration set-up
    # (:func:`.calibration.calibration_setup`) and the pilot simulations that apply the
    # decision rule (:mod:`mcal.workflow.pilot`) are functions of a Campaign, not its methods:
    # a Campaign simulates nothing and draws no random numbers.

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
        inference_problem(self, table=())  # the inference section's meaning (no moments drawn)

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
