"""The Digital Calibration Certificate of one unit: ``certificate_<unit>.xml`` to the PTB DCC
schema 3.3.0 (https://ptb.de/dcc/v3.3.0/) with its numbers in D-SI 2.2.1 (https://ptb.de/si/).

What goes where:

- ``administrativeData``: the software (mcal, its version, the SHA-256 of its files), the
  ``coreData`` (country, language, the certificate number, the dates of receipt, calibration
  and issue, the place), the item (the serial as the customer's identification), the
  calibration laboratory, the person authorising it, the customer, and the ``statements``:
  the decision rule, the unit's statement of conformity (``dcc:conformity``), the
  specification's source, the traceability statement and the definition of g (a non-SI unit
  of the coefficients: ``dcc:nonSIUnit``, ``dcc:nonSIDefinition``).
- ``measurementResults``: one ``measurementResult`` with the method (the scheme and model) and
  one ``result`` per coefficient, its value and expanded uncertainty as a D-SI ``si:real``
  with ``si:measurementUncertaintyUnivariate/si:expandedMU`` (U, k, p) — D-SI 2.2.1's form;
  ``si:expandedUnc`` is its deprecated predecessor — and the coefficient's ILAC-G8 statement
  as ``measurementMetaData`` with ``dcc:conformity``.

Values are written as the PDF prints them (GUM 7.2.6 / ILAC-P14 rounding, U rounded up to two
digits); calibration.json keeps full precision. A unit of the coefficients that is not an SI
unit is written with D-SI's non-SI marker ``|`` and defined in the statements. Text the user
supplies (the lab section, serials) reaches the XML only as escaped element content
(ElementTree). Items the lab has not stated read "not stated", as on the PDF.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

from ..analysis.calibration.results import NOT_STATED
from ..physics.coefficients import COEFFICIENTS, STANDARD_GRAVITY
from . import format as fmt
from .statements import conformity_words, gravity_words

DCC = "https://ptb.de/dcc"
SI = "https://ptb.de/si"
SCHEMA_VERSION = "3.3.0"
SCHEMA_LOCATION = "https://ptb.de/dcc https://ptb.de/dcc/v3.3.0/dcc.xsd"
XSI = "http://www.w3.org/2001/XMLSchema-instance"
ET.register_namespace("dcc", DCC)
ET.register_namespace("si", SI)

#: mcal's statements -> DCC's dcc:conformity (stringConformityStatementStatusType).
CONFORMITY = {
    "accept": "pass",
    "pass": "pass",
    "conditional pass": "conditionalPass",
    "conditional fail": "conditionalFail",
    "reject": "fail",
    "fail": "fail",
}
#: Coefficient units that are SI units, in D-SI notation; others get the non-SI marker.
DSI_UNITS = {"rad": "\\radian", "1": "\\one"}
#: Words of each coefficient group.
MEANING = {
    "k0": "bias",
    "k1": "scale factor",
    "E": "installation (misalignment) error",
}
_DATE = re.compile(r"\d{4}-\d{2}-\d{2}")


def _e(parent, tag: str, text: str | None = None, ns: str = DCC, **attrib) -> ET.Element:
    el = ET.SubElement(parent, f"{{{ns}}}{tag}", attrib)
    if text is not None:
        el.text = text
    return el


def _text(parent, tag: str, words: str) -> ET.Element:
    """A dcc:textType / richContentType element with one English content."""
    el = _e(parent, tag)
    _e(el, "content", words, lang="en")
    return el


def _contact(parent, tag: str, name: str | None, address: str | None) -> None:
    c = _e(parent, tag)
    _text(c, "name", name or NOT_STATED)
    loc = _e(c, "location")
    _text(loc, "further", address or NOT_STATED)


def _dates(text: str | None) -> list[str]:
    return _DATE.findall(text or "")


def dsi_unit(unit: str) -> str:
    r"""A coefficient's unit in D-SI notation: an SI unit ("\radian"), or mcal's
    words with D-SI's non-SI marker ("|pulse/s/g", as PTB's dsiUnits reads it).

    Parameters
    ----------
    unit : str
        The unit in mcal's words (:func:`mcal.physics.coefficients.units_of`).

    Returns
    -------
    str
        The D-SI unit string.

    References
    ----------
    PTB, D-SI 2.2.1 (the Digital System of Units), https://ptb.de/si/.
    """
    return DSI_UNITS.get(unit, "|" + unit)


def _statement(parent, name: str, declaration: str, **extra) -> ET.Element:
    st = _e(parent, "statement")
    _text(st, "name", name)
    for key in ("norm", "reference"):
        if extra.get(key):
            _e(st, key, extra[key])
    _text(st, "declaration", declaration)
    if extra.get("conformity"):
        _e(st, "conformity", extra["conformity"])
    if extra.get("non_si_definition"):
        _e(st, "nonSIDefinition", extra["non_si_definition"])
        _e(st, "nonSIUnit", extra["non_si_unit"])
    return st


def _administrative(root, unit, file) -> None:
    """The DCC's administrativeData: software, core data, the item and the people, the
    statements.
    """
    adm = _e(root, "administrativeData")
    sw = _e(_e(adm, "dccSoftware"), "software")
    _text(sw, "name", "mcal")
    _e(sw, "release", file.software.get("mcal") or file.mcal_version)
    _e(sw, "type", "application")
    _text(
        sw,
        "description",
        "accelerometer calibration on turntables; SHA-256 of its installed files "
        + (file.software.get("sha256") or "not recorded"),
    )
    _core(adm, unit, file)
    item = _e(_e(adm, "items"), "item")
    _text(item, "name", file.lab.get("item") or f"accelerometer triad {unit.serial}")
    if file.lab.get("condition"):
        _text(item, "description", f"condition on receipt: {file.lab['condition']}")
    ident = _e(_e(item, "identifications"), "identification")
    _e(ident, "issuer", "customer")
    _e(ident, "value", unit.serial)
    _text(ident, "name", "serial number")

    _contact(
        _e(adm, "calibrationLaboratory"), "contact", file.lab.get("name"), file.lab.get("address")
    )
    person = _e(_e(adm, "respPersons"), "respPerson")
    _text(_e(person, "person"), "name", file.lab.get("authorised_by") or NOT_STATED)
    _e(person, "role", "authorises the certificate")
    _e(person, "mainSigner", "true")
    _contact(adm, "customer", file.lab.get("customer"), file.lab.get("customer_address"))

    _statements(adm, unit, file)


def _core(adm, unit, file) -> None:
    """The DCC's coreData: country, languages, the certificate number and the dates."""
    lab = file.lab
    core = _e(adm, "coreData")
    _e(core, "countryCodeISO3166_1", lab.get("country") or "ZZ")
    _e(core, "usedLangCodeISO639_1", "en")
    _e(core, "mandatoryLangCodeISO639_1", "en")
    assert unit.certificate_id is not None  # only a valid unit has a certificate
    _e(core, "uniqueIdentifier", unit.certificate_id)
    issued = file.run_info["date"]
    received = _dates(lab.get("received"))
    if received:
        _e(core, "receiptDate", received[0])
    measured = _dates(lab.get("measured")) or [issued]
    _e(core, "beginPerformanceDate", min(measured))
    _e(core, "endPerformanceDate", max(measured))
    _e(core, "performanceLocation", "other" if lab.get("location") else "laboratory")
    _e(core, "issueDate", issued)


def _statements(adm, unit, file) -> None:
    """The DCC's statements: the decision rule, the conformity, the specification, the
    traceability, the unit g, what the lab did not state, deviations and conditions.
    """
    lab = file.lab
    sts = _e(adm, "statements")
    d = unit.decision
    assert d is not None  # a valid unit has its decision
    _statement(sts, "Decision rule", file.decision_rule, norm="ILAC-G8:09/2019")
    _statement(
        sts,
        "Statement of conformity",
        d.text,
        conformity="pass" if d.conforms else ("fail" if d.failed else "conditionalPass"),
    )
    _statement(
        sts,
        "Specification",
        file.specification or "not stated (tolerances.source)",
    )
    _statement(sts, "Metrological traceability", file.traceability or NOT_STATED)
    g = file.gravity or {}
    value = g.get("value", STANDARD_GRAVITY)
    _statement(
        sts,
        "The unit g",
        gravity_words(file),
        non_si_definition=f"1 g = {value:.6g} m s^-2",
        non_si_unit="g",
    )
    assumed = []
    if not lab.get("country"):
        assumed.append("the country is written ZZ (unknown): lab.country is not stated")
    if not _dates(lab.get("measured")):
        assumed.append(
            "the performance dates are the date of the evaluation: the dates of the "
            "calibration are not stated (lab.measured)"
        )
    if assumed:
        _statement(sts, "Not stated by the laboratory", "; ".join(assumed))
    for key, label in (("deviations", "Deviations from the method"),
                       ("environment", "Environmental conditions"),
                       ("adjustment", "Adjustment or repair")):  # fmt: skip
        _statement(sts, label, lab.get(key) or NOT_STATED)


def _real(parent, value: float, U: float, k: float, p: float, unit: str) -> None:
    v, u_text = fmt.result(value, U)  # as the PDF prints them
    real = _e(parent, "real", ns=SI)
    _e(real, "value", v, ns=SI)
    _e(real, "unit", dsi_unit(unit), ns=SI)
    mu = _e(_e(real, "measurementUncertaintyUnivariate", ns=SI), "expandedMU", ns=SI)
    _e(mu, "valueExpandedMU", u_text, ns=SI)
    _e(mu, "coverageFactor", f"{max(k, 1.0):.4f}", ns=SI)
    _e(mu, "coverageProbability", f"{p:.6f}", ns=SI)


def _results(root, unit, file) -> None:
    mrs = _e(root, "measurementResults")
    mr = _e(mrs, "measurementResult")
    _text(mr, "name", "Accelerometer coefficients")
    method = _e(_e(mr, "usedMethods"), "usedMethod")
    _text(method, "name", f"Static multi-position calibration on a turntable, scheme "
                          f"{file.scheme['name']}")  # fmt: skip
    _text(
        method,
        "description",
        f"{unit.positions} positions ({', '.join(file.scheme['codes'])}); model U_i = k0_i + "
        "k1_i f_i + E_ij f_j + E_ik f_k (Xu et al. 2019, eq. 5-6), least squares (eq. 9); "
        f"tilt convention {file.convention}; coefficients in the {file.form} form; uncertainty "
        "per JCGM 100:2008 with the budget of the PDF certificate"
        + (f"; laboratory procedure {file.lab['method']}" if file.lab.get("method") else ""),
    )
    results = _e(mr, "results")
    p = file.coverage_probability
    rule = unit.decision.rule if unit.decision else "simple"
    for name in COEFFICIENTS:
        c = unit.coefficients[name]
        group = name.split("_")[0]
        res = _e(results, "result")
        _text(res, "name", name)
        _text(res, "description", f"{MEANING[group]} of accelerometer {name.split('_')[1]}")
        q = _e(_e(res, "data"), "quantity")
        _text(q, "name", name)
        _real(q, c.value, c.U, c.k, p, c.unit)
        words = conformity_words(c, rule)
        if words is not None:
            meta = _e(_e(q, "measurementMetaData"), "metaData")
            _text(meta, "name", "Statement of conformity (ILAC-G8:09/2019 §4.2)")
            _text(meta, "declaration", words)
            _e(meta, "conformity", CONFORMITY[c.statement])


def dcc_xml(unit, file) -> bytes:
    """The unit's Digital Calibration Certificate, ``certificate_<unit>.xml``, to
    the PTB DCC schema 3.3.0: administrative data, the results as D-SI 2.2.1 ``si:real`` with
    ``si:measurementUncertaintyUnivariate/si:expandedMU`` (U, k, p), and statements with the
    decision rule and conformity.

    Parameters
    ----------
    unit : UnitCalibration
        The unit's record (a valid one).
    file : CalibrationFile
        calibration.json's content (lab, scheme, decision rule, software).

    Returns
    -------
    bytes
        The XML document, UTF-8.

    References
    ----------
    PTB, Digital Calibration Certificate (DCC) schema 3.3.0; ISO/IEC 17025:2017 §7.8.
    """
    root = ET.Element(
        f"{{{DCC}}}digitalCalibrationCertificate",
        {"schemaVersion": SCHEMA_VERSION, f"{{{XSI}}}schemaLocation": SCHEMA_LOCATION},
    )
    ET.register_namespace("xsi", XSI)
    _administrative(root, unit, file)
    _results(root, unit, file)
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"


__all__ = ["CONFORMITY", "SCHEMA_VERSION", "dcc_xml", "dsi_unit"]
