"""A validated campaign: the config's spec and its identity (what the engine and the analysis
are given is resolved from it by :mod:`.resolve`).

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
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import ValidationError

from .._repr import compact
from ..engine.simulate import BLOCK
from ..errors import ConfigError, SchemeError
from ..physics.coefficients import COEFFICIENTS
from . import resolve
from .inference import inference_problem
from .loading import read_yaml, schema_error
from .schema import CampaignSpec

#: Each writing command's folder and the config key that sets it (Campaign.folder).
FOLDER_KEYS = {
    "run": "output.dir",
    "calibrate": "output.calibration_dir",
    "infer": "output.attribution_dir",
    "design": "output.design_dir",
}
#: Working memory per sample of a chunk (per-position outputs and temporaries), generous.
CHUNK_BYTES_PER_SAMPLE = 4096
#: The views a Campaign once had, and where they are now (Campaign.__getattr__'s message).
MOVED = {
    **{
        name: f"mcal.config.resolve.{name}(campaign)"
        for name in (
            "scheme",
            "nominal",
            "tolerances",
            "tolerance_source",
            "limits",
            "spread",
            "sweep_values",
            "table_errors",
            "model_terms",
            "decision_rule",
            "sample_table_bytes",
        )
    },
    "tilt": "mcal.config.resolve.tilt(campaign, sweep_value)",
    "simulation_model": "mcal.config.resolve.engine_model(campaign, sweep_value, acceptance)",
    "form": "campaign.spec.unit.form",
    "priors": "mcal.config.resolve.campaign_setup(campaign).priors()",
}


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

    # --- what the other layers resolve from it ------------------------------------------
    # The engine model, the analysis set-up and the views they are made of (scheme, nominal,
    # tolerances, limits, tilt, decision rule...) are the pure functions of :mod:`.resolve`;
    # the inference problem and the calibration set-up those of :mod:`.inference` and
    # :mod:`.calibration`; the pilot simulations run in the workflow (:mod:`mcal.workflow.pilot`).
    # A Campaign holds the validated spec and its identity, simulates nothing and draws no
    # random numbers.

    def __getattr__(self, name: str):
        """A clear error for a view that moved to :mod:`mcal.config.resolve`."""
        where = MOVED.get(name)
        if where is None:
            raise AttributeError(f"'Campaign' object has no attribute {name!r}")
        raise AttributeError(
            f"Campaign.{name} is no longer an attribute: a Campaign holds the validated spec "
            f"and its identity only; use {where}"
        )

    # --- meaning checks ------------------------------------------------------------------

    def check(self, available: int | None = None) -> None:
        """Checks that need more than the schema; raises :class:`ConfigError`."""
        try:
            resolve.scheme(self)  # builds and checks it (codes, handedness, rank)
        except SchemeError as e:
            raise ConfigError(f"config error in {self.source}: scheme: {e}") from None
        try:
            lower, upper = resolve.limits(self)  # relative tolerances need nonzero nominals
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
        rule = resolve.decision_rule(self)
        if rule.w is not None:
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
