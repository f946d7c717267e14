"""The Python API and the typed results (issue 'Foundations', items 1, 2, 4, 5, 7).

The API must give the CLI's numbers; summary.json / verdict.json are the serialisations of
typed models, validated against the shipped JSON Schemas; importing mcal changes nothing
process-wide and the core imports without the report stack.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import jsonschema
import pandas as pd
import pytest
import yaml

import mcal
from mcal import schemas
from mcal.analysis.attribution.results import VerdictFile
from mcal.analysis.campaign_results import SCHEMA_VERSION, CampaignSummary
from mcal.cli import main
from mcal.errors import ConfigError, InputError
from mcal.io.results import read_results

from .conftest import base_config

ROOT = Path(__file__).parents[1]
ATTRIBUTION = ROOT / "configs" / "xu2019-attribution.yaml"
MEASURED = ROOT / "configs" / "xu2019-measured.csv"


def _strip(summary: dict) -> dict:
    """The summary without the run's timing and host and the config's source (a file name or
    '<mapping>'), which differ between two runs of the same campaign."""
    return {k: v for k, v in summary.items() if k not in ("run_info", "source")}


@pytest.fixture
def small(tmp_path):
    cfg = base_config(monte_carlo={"samples": 1500})
    cfg["output"] = {"dir": str(tmp_path / "cli"), "samples": True}
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return cfg, path


# --- run() on a Campaign, a dict or a path --------------------------------------------------


def test_run_takes_a_campaign_a_dict_or_a_path_with_the_same_numbers(small):
    cfg, path = small
    a = mcal.run(mcal.load_config(path)).summary
    b = mcal.run(cfg).summary
    c = mcal.run(path).summary
    d = mcal.run(str(path)).summary
    assert _strip(a) == _strip(b) == _strip(c) == _strip(d)


def test_run_of_a_bad_dict_is_the_config_error_of_the_file(small):
    cfg, _ = small
    cfg["noise"] = {"white": -1}
    with pytest.raises(ConfigError, match="noise.white"):
        mcal.run(cfg)


def test_with_overrides_on_a_key_path_equals_editing_the_file(small, tmp_path):
    cfg, path = small
    edited = dict(cfg, tilt=dict(cfg["tilt"], alpha={"dist": "uniform", "low": -20, "high": 20}))
    edited["noise"] = {"white": 3e-5}
    p2 = tmp_path / "edited.yaml"
    p2.write_text(yaml.safe_dump(edited))
    over = mcal.load_config(path).with_overrides(
        {"tilt.alpha": {"dist": "uniform", "low": -20, "high": 20}, "noise.white": 3e-5}
    )
    assert _strip(mcal.run(over).summary)["results"] == _strip(mcal.run(p2).summary)["results"]


def test_with_overrides_validates_again_and_names_the_path(small):
    _, path = small
    campaign = mcal.load_config(path)
    with pytest.raises(ConfigError, match="noise.white"):
        campaign.with_overrides({"noise.white": -3})
    with pytest.raises(ConfigError, match="'seed.x'"):
        campaign.with_overrides({"seed.x": 1})


def test_save_writes_exactly_what_the_cli_writes(small, tmp_path):
    _, path = small
    assert main(["run", str(path), "--no-report"]) == 0
    api = tmp_path / "api"
    mcal.run(path).save(api, report=False)
    cli = tmp_path / "cli"
    assert sorted(p.name for p in api.iterdir()) == sorted(p.name for p in cli.iterdir())
    s_api, prev_api, conf_api = read_results(api)
    s_cli, prev_cli, conf_cli = read_results(cli)
    assert _strip(s_api.as_dict()) == _strip(s_cli.as_dict())
    pd.testing.assert_frame_equal(prev_api, prev_cli)
    pd.testing.assert_frame_equal(
        pd.read_parquet(api / "samples.parquet"), pd.read_parquet(cli / "samples.parquet")
    )
    assert conf_api == conf_cli


def test_coefficients_is_one_row_per_sweep_value_and_coefficient(small):
    cfg, _ = small
    cfg["sweep"] = {"tilt": {"angle": "alpha", "values": [5, 30, 60]}}
    result = mcal.run(cfg)
    table = result.coefficients
    assert len(table) == 3 * 12
    assert table.groupby("sweep_value").size().tolist() == [12, 12, 12]
    # Each row is the summary's own entry, not a recomputation.
    row = table[(table.sweep_value == 30) & (table.coefficient == "E_xy")].iloc[0]
    entry = result.summary["results"][1]["coefficients"]["E_xy"]
    assert row.std_err == entry["std_err"] and row.pass_rate == entry["pass"]["rate"]


# --- attribution on data ---------------------------------------------------------------------


def test_attribute_takes_a_dataframe_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    measured = pd.read_csv(MEASURED, comment="#")
    verdicts = mcal.attribute(ATTRIBUTION, measured)
    assert [v.serial for v in verdicts] == ["SN-A", "SN-B", "SN-C"]
    assert [v.verdict for v in verdicts] == ["accept", "suspect-turntable", "reject-unit"]
    assert list(tmp_path.iterdir()) == []
    # The same numbers as from the file (unit k's random stream is fixed by the seed and k).
    from_file = mcal.infer(ATTRIBUTION, MEASURED).verdicts
    assert [v.p_tilt_beyond_spec for v in verdicts] == [v.p_tilt_beyond_spec for v in from_file]


# --- typed results and their schemas ---------------------------------------------------------


def test_summary_round_trips_through_json(small):
    cfg, _ = small
    record = mcal.run(cfg).record
    text = record.to_json()
    again = CampaignSummary.from_json(text)
    assert again == record
    assert json.loads(text)["schema_version"] == SCHEMA_VERSION


def test_verdict_file_round_trips_through_json():
    result = mcal.infer(ATTRIBUTION, MEASURED)
    text = result.file.to_json()
    assert VerdictFile.from_json(text) == result.file


@pytest.mark.parametrize("name", sorted(schemas.FILES))
def test_shipped_schemas_are_the_models_schemas(name):
    """`python -m mcal.schemas` regenerates them; a model change without it fails here."""
    assert schemas.load(name) == json.loads(json.dumps(schemas.generate(name)))


def test_a_records_attributes_become_its_schema_fields_descriptions():
    """A model's numpydoc Attributes section is moved into its schema's properties (each
    field its entry, the model its summary), on a made-up model and on verdict.json's."""
    from pydantic import BaseModel

    class Made(BaseModel):
        """A made-up record.

        Attributes
        ----------
        a : float
            The first, in metres,
            over two lines.
        b : int
            The second.
        """

        a: float
        b: int
        c: str = ""

    d = Made.model_json_schema()
    schemas._fields_described(d)
    assert d["description"] == "A made-up record."
    assert d["properties"]["a"]["description"] == "The first, in metres, over two lines."
    assert d["properties"]["b"]["description"] == "The second."
    assert "description" not in d["properties"]["c"]
    unit = schemas.load("verdict.schema.json")["$defs"]["UnitVerdict"]
    assert "Attributes" not in unit["description"]
    assert "| data)" in unit["properties"]["p_tilt_beyond_spec"]["description"]


def test_demo_outputs_validate_against_the_shipped_schemas(tmp_path):
    out = tmp_path / "demo"
    assert main(["run", str(ROOT / "configs" / "demo.yaml"), "--samples", "4000", "-o", str(out),
                 "--no-report"]) == 0  # fmt: skip
    summary = json.loads((out / "summary.json").read_text())
    jsonschema.validate(summary, schemas.load("summary.schema.json"))
    inf = tmp_path / "inf"
    assert main(["infer", str(ATTRIBUTION), "--measured", str(MEASURED), "-o", str(inf),
                 "--no-report"]) == 0  # fmt: skip
    verdict = json.loads((inf / "verdict.json").read_text())
    jsonschema.validate(verdict, schemas.load("verdict.schema.json"))
    # The schemas can fail: a summary missing a required field does not validate.
    del summary["results"]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(summary, schemas.load("summary.schema.json"))


def test_report_of_a_folder_from_another_schema_version_is_one_line(small, tmp_path):
    cfg, path = small
    assert main(["run", str(path), "--no-report"]) == 0
    folder = tmp_path / "cli"
    s = json.loads((folder / "summary.json").read_text())
    s["schema_version"] = 1
    (folder / "summary.json").write_text(json.dumps(s))
    with pytest.raises(InputError, match="schema version 1 .*reads version 3"):
        read_results(folder)


# --- config strictness -----------------------------------------------------------------------


def test_duplicate_keys_are_an_error_naming_the_key_and_both_lines(tmp_path):
    p = tmp_path / "dup.yaml"
    text = yaml.safe_dump(base_config())
    p.write_text(text + "noise:\n  white: 2.0e-5\n")
    first = 1 + text.splitlines().index("noise:")
    last = len(text.splitlines()) + 1
    with pytest.raises(ConfigError) as e:
        mcal.load_config(p)
    msg = str(e.value)
    assert f"key 'noise' is given twice, at line {first} and at line {last}" in msg
    assert "\n" not in msg


def test_duplicate_nested_keys_are_an_error_too(tmp_path):
    p = tmp_path / "dup.yaml"
    p.write_text(
        yaml.safe_dump(base_config()).replace(
            "  white: 1.0e-05\n", "  white: 1.0e-05\n  white: 3.0e-05\n"
        )
    )
    with pytest.raises(ConfigError, match="key 'white' is given twice, at line 5 and at line 6"):
        mcal.load_config(p)


def test_plain_scientific_notation_is_still_a_number(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(base_config()).replace("white: 1.0e-05", "white: 1e-5"))
    assert mcal.load_config(p).spec.noise.white == 1e-5


# --- no process-wide side effects; the core without the report stack ------------------------


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )


def test_importing_mcal_and_plotting_leaves_matplotlib_alone():
    r = _python(
        """
        import matplotlib
        matplotlib.use("svg")
        import numpy as np
        import mcal, mcal.report.plots
        from mcal.report import plots
        import mcal.engine.allocator
        x = np.random.default_rng(1).normal(size=(2000, 2))
        assert plots.corner(x, ["a", "b"], levels=(0.5, 0.9), spec=1.0).startswith(b"\\x89PNG")
        assert matplotlib.get_backend().lower() == "svg", matplotlib.get_backend()
        import matplotlib.pyplot as plt
        assert plt.get_fignums() == []
        print("ok")
        """
    )
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr


def test_the_core_engine_runs_without_the_report_stack_or_emcee():
    """Blocks matplotlib, jinja2, weasyprint and emcee at import: load, run and summarise
    must work; asking for a PDF names the extra to install."""
    r = _python(
        f"""
        import sys
        BLOCKED = {{"matplotlib", "jinja2", "weasyprint", "emcee", "pyarrow"}}
        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in BLOCKED:
                    raise ImportError(f"blocked: {{name}}")
        sys.meta_path.insert(0, Block())
        import mcal, yaml
        sys.path.insert(0, {str(ROOT)!r})
        from tests.conftest import base_config
        result = mcal.run(base_config())
        assert result.summary["results"][0]["coefficients"]["E_xy"]["std_err"] > 0
        try:
            result.save({str(ROOT / "reports" / ".never")!r})
        except mcal.McalError as e:
            print(e)
        """
    )
    assert r.returncode == 0, r.stderr
    assert "pip install 'mcal[report]'" in r.stdout
    assert not (ROOT / "reports" / ".never").exists()


def test_version_comes_from_the_installed_metadata():
    from importlib.metadata import version

    assert mcal.__version__ == version("mcal")


def test_citation_and_license_match_the_package_metadata():
    from importlib.metadata import metadata

    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    assert cff["version"] == mcal.__version__
    assert cff["license"] == metadata("mcal")["License-Expression"] == "MIT"
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")
    paper = cff["references"][0]
    assert paper["year"] == 2019 and paper["authors"][0]["family-names"] == "Xu"


def test_every_result_object_prints_in_one_short_line(small, tmp_path):
    """repr of the result objects (issue 21): one line, at most 160 characters, whatever
    they hold; the content stays in the attributes."""
    from mcal._repr import WIDTH

    campaign = mcal.load_config(small[0])
    run = mcal.run(campaign)
    cfg = ROOT / "configs" / "xu2019-attribution.yaml"
    measured = ROOT / "configs" / "xu2019-measured.csv"
    inferred = mcal.infer(cfg, measured)
    calibrated = mcal.calibrate(
        ROOT / "configs" / "demo.yaml", ROOT / "configs" / "demo-station.csv", attribution=False
    )
    objects = [
        campaign,
        run,
        run.record,
        run.runs[0],
        inferred,
        inferred.problem,
        inferred.units[0],
        inferred.verdicts[0],
        inferred.file,
        calibrated,
        calibrated.units[0],
        calibrated.file,
        run.save(tmp_path / "out", report=False),
    ]
    for obj in objects:
        text = repr(obj)
        assert "\n" not in text and len(text) <= WIDTH, (type(obj).__name__, text)
        assert type(obj).__name__ in text
    assert "SN-A" in repr(inferred.verdicts[0]) and inferred.verdicts[0].verdict in repr(
        inferred.verdicts[0]
    )
