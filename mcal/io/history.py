"""The calibration history (issue 26 item 1): every ``mcal calibrate`` and ``mcal infer`` result
folder as rows of a database, queryable by unit, table, station and session.

A history is any SQLAlchemy URL: an embedded SQLite file (``sqlite:///reports/history.db``)
or a lab's server (``postgresql://…``). What is stored, per result folder (a *run*):

- ``runs``: the run's identity — the SHA-256 of its ``manifest.json`` (each file the run wrote
  with its own SHA-256), the command, the campaign's name and config SHA-256, the time and the
  folder. Appending a folder whose manifest is already stored adds nothing: the same run
  twice is stored once.
- ``records``: one row per unit of the run — serial, turntable (``lab.turntable``, or the
  unit's ``table`` column of the raw or measured file), station (``lab.station``), session
  (the run's date, or the unit's ``session`` column), time, status,
  decision, attribution verdict, P(table beyond its levelling spec), the tilt estimates (α,
  β with their u: the joint fit of ``mcal calibrate``, or attribution's posterior median and
  sd).
- ``coefficients``: one row per record and coefficient (and fitted term) with value and U.

One folder is appended in one transaction: concurrent writers each add whole runs or nothing.
The schema is versioned (``mcal_meta.schema_version``) and reached by numbered migrations
(``mcal_migrations``), applied when a history is opened; a database without ``mcal_meta`` is
not an mcal history, and one whose schema is newer than this mcal's is refused ("upgrade mcal").
A locked database (another writer's transaction) is retried for :data:`LOCK_WAIT_S`, then
refused in one line.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import time
from collections.abc import Callable
from pathlib import Path

from ..errors import InputError

#: The schema this mcal writes: 1 the runs, records and coefficients; 2 each coefficient's
#: combined standard uncertainty u_c and each record's conformity as received (for the drift
#: between calibrations and the calibration intervals).
SCHEMA_VERSION = 2
#: How long a locked database is retried before the one-line error [s].
LOCK_WAIT_S = 10.0
#: The result files a history reads, by command.
RESULTS = {"calibrate": "calibration.json", "infer": "verdict.json"}


class HistoryError(InputError):
    """A history that cannot be used (one line naming the URL and what is wrong)."""


def _tables(version: int = SCHEMA_VERSION):
    """The tables of schema ``version`` (migration 1 creates version 1's)."""
    import sqlalchemy as sa

    md = sa.MetaData()
    sa.Table(
        "mcal_meta",
        md,
        sa.Column("key", sa.String(64), primary_key=True),
        sa.Column("value", sa.String(256), nullable=False),
    )
    sa.Table(
        "mcal_migrations",
        md,
        sa.Column("version", sa.Integer, primary_key=True),
        sa.Column("description", sa.String(256), nullable=False),
        sa.Column("applied_utc", sa.String(32), nullable=False),
    )
    sa.Table(
        "runs",
        md,
        sa.Column("run_id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("manifest_sha256", sa.String(64), nullable=False, unique=True),
        sa.Column("command", sa.String(32), nullable=False),
        sa.Column("name", sa.String(256)),
        sa.Column("config_sha256", sa.String(64)),
        sa.Column("created_utc", sa.String(32)),
        sa.Column("folder", sa.String(1024)),
    )
    sa.Table(
        "records",
        md,
        sa.Column("record_id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("run_id", sa.Integer, sa.ForeignKey("runs.run_id"), nullable=False),
        sa.Column("unit", sa.String(128), nullable=False),
        sa.Column("turntable", sa.String(256)),
        sa.Column("station", sa.String(256)),
        sa.Column("session", sa.String(64)),
        sa.Column("time_utc", sa.String(32)),
        sa.Column("status", sa.String(16)),
        sa.Column("decision", sa.String(64)),
        sa.Column("verdict", sa.String(64)),
        sa.Column("p_table_beyond", sa.Float),
        sa.Column("tilt_alpha", sa.Float),
        sa.Column("u_tilt_alpha", sa.Float),
        sa.Column("tilt_beta", sa.Float),
        sa.Column("u_tilt_beta", sa.Float),
        *([sa.Column("conforms", sa.Boolean)] if version >= 2 else []),
        sa.Index("ix_records_table_session", "turntable", "session"),
        sa.Index("ix_records_unit_time", "unit", "time_utc"),
    )
    sa.Table(
        "coefficients",
        md,
        sa.Column("record_id", sa.Integer, sa.ForeignKey("records.record_id"), nullable=False),
        sa.Column("name", sa.String(32), nullable=False),
        sa.Column("value", sa.Float),
        sa.Column("U", sa.Float),
        # u_c, not u: SQLite's column names ignore case, and U is there
        *([sa.Column("u_c", sa.Float)] if version >= 2 else []),
        sa.Index("ix_coefficients_record", "record_id"),
        sa.Index("ix_coefficients_name", "name"),
    )
    return md


def _migration_1(conn) -> None:
    md = _tables(1)
    for name in ("runs", "records", "coefficients"):
        md.tables[name].create(conn)


def _migration_2(conn) -> None:
    import sqlalchemy as sa

    conn.execute(sa.text("ALTER TABLE coefficients ADD COLUMN u_c FLOAT"))
    conn.execute(sa.text("ALTER TABLE records ADD COLUMN conforms BOOLEAN"))


#: The numbered migrations: version -> (what it does, how). A migration's step is frozen once
#: released: it builds on the schema the one before left.
MIGRATIONS: dict[int, tuple[str, Callable]] = {
    1: (
        "runs, records and coefficients, indexed by table and session and by unit and time",
        _migration_1,
    ),
    2: (
        "each coefficient's standard uncertainty u and each record's conformity as received "
        "(rows stored before have them null)",
        _migration_2,
    ),
}


class History:
    """An open history (:func:`open_history`).

    Parameters
    ----------
    url : str
        Its SQLAlchemy URL.
    engine : sqlalchemy.engine.Engine
        Its engine (:func:`make_engine`).
    """

    def __init__(self, url: str, engine) -> None:
        self.url = url
        self.engine = engine
        self.tables = _tables(SCHEMA_VERSION).tables

    def _retry(self, work):
        """``work(conn)`` in one transaction, retried while the database is locked."""
        import sqlalchemy as sa

        deadline = time.monotonic() + LOCK_WAIT_S
        while True:
            try:
                with self.engine.begin() as conn:
                    return work(conn)
            except sa.exc.OperationalError as e:
                lock = "lock" in str(e).lower()  # SQLite's "locked", PostgreSQL's lock timeout
                if not lock or time.monotonic() > deadline:
                    if lock:
                        raise HistoryError(
                            f"history {self.url}: the database is locked by another writer "
                            f"(retried for {LOCK_WAIT_S:g} s); try again when it has finished"
                        ) from None
                    raise HistoryError(f"history {self.url}: {str(e.orig)[:200]}") from None
                time.sleep(0.2)

    def append_folder(self, folder: str | Path) -> int:
        """Append a result folder of ``mcal calibrate`` or ``mcal infer`` (its manifest and
        result file); the number of records added (0 when the run is already stored).
        """
        folder = Path(folder)
        run, records = _read_folder(folder)
        t = self.tables

        def work(conn) -> int:
            import sqlalchemy as sa

            runs = t["runs"]
            have = conn.execute(
                sa.select(runs.c.run_id).where(runs.c.manifest_sha256 == run["manifest_sha256"])
            ).first()
            if have is not None:
                return 0
            run_id = conn.execute(runs.insert().values(**run)).inserted_primary_key[0]
            rec_cols, co_cols = set(t["records"].c.keys()), set(t["coefficients"].c.keys())
            for rec, coefficients in records:
                row = {k: v for k, v in rec.items() if k in rec_cols}  # this schema's columns
                rid = conn.execute(
                    t["records"].insert().values(run_id=run_id, **row)
                ).inserted_primary_key[0]
                if coefficients:
                    conn.execute(
                        t["coefficients"].insert(),
                        [
                            {"record_id": rid, **{k: v for k, v in c.items() if k in co_cols}}
                            for c in coefficients
                        ],
                    )
            return len(records)

        import sqlalchemy as sa

        try:
            return self._retry(work)
        except sa.exc.IntegrityError:
            # Another writer stored the same run between this one's check and its insert: the
            # unique manifest SHA-256 rolled this transaction back whole; the run is stored once.
            with self.engine.connect() as conn:
                runs = t["runs"]
                q = sa.select(runs.c.run_id).where(runs.c.manifest_sha256 == run["manifest_sha256"])
                if conn.execute(q).first() is not None:
                    return 0
            raise

    def frame(self):
        """Every coefficient row with its record and run, as a pandas DataFrame."""
        import pandas as pd
        import sqlalchemy as sa

        t = self.tables
        q = (
            sa.select(
                t["runs"].c.command,
                t["runs"].c.name,
                t["runs"].c.manifest_sha256,
                t["runs"].c.folder,
                *[c for c in t["records"].c if c.name not in ("record_id", "run_id")],
                t["coefficients"].c.name.label("coefficient"),
                *[c for c in t["coefficients"].c if c.name not in ("record_id", "name")],
            )
            .select_from(t["runs"].join(t["records"]).join(t["coefficients"], isouter=True))
            .order_by(t["records"].c.record_id, t["coefficients"].c.name)
        )
        with self.engine.connect() as conn:
            return pd.read_sql(q, conn)

    def session_tilts(self):
        """Each turntable's tilt per session, as a DataFrame (turntable, session, units,
        alpha, u_alpha, beta, u_beta [arcsec]): the inverse-variance mean of the session's
        valid records that carry a tilt estimate with its u, sessions in date order. Records
        of one run with the same estimate (``mcal infer``'s pooled units share one tilt
        posterior) count as one estimate, not as independent ones.
        """
        import numpy as np
        import pandas as pd
        import sqlalchemy as sa

        r = self.tables["records"]
        q = sa.select(r.c.run_id, r.c.turntable, r.c.session, r.c.tilt_alpha, r.c.u_tilt_alpha,
                      r.c.tilt_beta, r.c.u_tilt_beta).where(r.c.status == "valid")  # fmt: skip
        with self.engine.connect() as conn:
            f = pd.read_sql(q, conn)
        f = f.dropna(subset=["tilt_alpha", "u_tilt_alpha", "tilt_beta", "u_tilt_beta"])
        f = f[(f.u_tilt_alpha > 0) & (f.u_tilt_beta > 0)]
        rows = []
        for (table, session), g in f.groupby(["turntable", "session"], dropna=False):
            row = {"turntable": table, "session": session, "units": len(g)}
            g = g.drop_duplicates(
                ["run_id", "tilt_alpha", "u_tilt_alpha", "tilt_beta", "u_tilt_beta"]
            )
            for a in ("alpha", "beta"):
                w = 1.0 / np.square(g[f"u_tilt_{a}"].to_numpy())
                row[a] = float(np.sum(w * g[f"tilt_{a}"].to_numpy()) / np.sum(w))
                row[f"u_{a}"] = float(1.0 / np.sqrt(np.sum(w)))
            rows.append(row)
        cols = ["turntable", "session", "units", "alpha", "u_alpha", "beta", "u_beta"]
        return pd.DataFrame(rows, columns=cols).sort_values(["turntable", "session"])

    def counts(self) -> dict[str, int]:
        """Rows per table."""
        import sqlalchemy as sa

        with self.engine.connect() as conn:
            return {
                n: int(
                    conn.execute(sa.select(sa.func.count()).select_from(self.tables[n])).scalar()
                )
                for n in ("runs", "records", "coefficients")
            }


def make_engine(url: str):
    """The SQLAlchemy engine of a history URL, waiting at most
    :data:`LOCK_WAIT_S` for a lock in each statement (SQLite's busy timeout, PostgreSQL's
    ``lock_timeout``).

    Parameters
    ----------
    url : str
        A SQLAlchemy URL (``sqlite:///reports/history.db``, ``postgresql://…``).

    Returns
    -------
    sqlalchemy.engine.Engine
    """
    import sqlalchemy as sa

    try:
        if url.startswith("sqlite"):
            return sa.create_engine(url, connect_args={"timeout": LOCK_WAIT_S})
        if url.startswith("postgresql"):
            options = f"-c lock_timeout={int(LOCK_WAIT_S * 1000)}"
            return sa.create_engine(url, connect_args={"options": options})
        return sa.create_engine(url)
    except (sa.exc.ArgumentError, ImportError, ValueError) as e:
        raise HistoryError(f"history {url!r}: not a database URL mcal can open ({e})") from None


def open_history(url: str, create: bool = True) -> History:
    """Open (creating or migrating) the history at a SQLAlchemy URL.

    Parameters
    ----------
    url : str
        The history's URL.
    create : bool
        Create a history where there is none; False refuses a database that holds no history
        yet (an SQLite file that is not there, an empty server database): what the reading
        commands do.

    Returns
    -------
    History

    Raises
    ------
    HistoryError
        Not a database URL SQLAlchemy knows, a database that is not an mcal history, a schema
        newer than this mcal's, or a locked database (after :data:`LOCK_WAIT_S`).
    """
    import sqlalchemy as sa

    engine = make_engine(url)
    none_yet = (
        f"history {url}: holds no mcal history yet; mcal history import DIR, or a run of a "
        "config with history.url, creates it"
    )
    if url.startswith("sqlite:///"):
        path = Path(url[len("sqlite:///") :])
        if path.is_dir():
            raise HistoryError(f"history {url}: {path} is a folder, not a database file")
        if not create and not path.exists():
            raise HistoryError(none_yet)
        if path.parent != Path("") and not path.parent.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
    h = History(url, engine)

    def migrate(conn) -> None:
        names = set(sa.inspect(conn).get_table_names())
        if "mcal_meta" not in names:
            if not names and not create:
                raise HistoryError(none_yet)
            if names:
                raise HistoryError(
                    f"history {url}: the database holds tables ({', '.join(sorted(names)[:4])}"
                    f"{', …' if len(names) > 4 else ''}) but is not an mcal history (no mcal_meta)"
                )
            h.tables["mcal_meta"].create(conn)
            h.tables["mcal_migrations"].create(conn)
            conn.execute(h.tables["mcal_meta"].insert().values(key="schema_version", value="0"))
        meta = h.tables["mcal_meta"]
        row = conn.execute(sa.select(meta.c.value).where(meta.c.key == "schema_version")).first()
        version = int(row[0]) if row is not None else 0
        if version > SCHEMA_VERSION:
            raise HistoryError(
                f"history {url}: its schema is version {version}, newer than this mcal's "
                f"{SCHEMA_VERSION}; upgrade mcal"
            )
        for v in range(version + 1, SCHEMA_VERSION + 1):
            words, step = MIGRATIONS[v]
            step(conn)
            conn.execute(
                h.tables["mcal_migrations"]
                .insert()
                .values(
                    version=v,
                    description=words,
                    applied_utc=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                )
            )
            conn.execute(meta.update().where(meta.c.key == "schema_version").values(value=str(v)))

    try:
        h._retry(migrate)
    except sa.exc.DatabaseError as e:
        raise HistoryError(f"history {url}: not a database ({str(e.orig)[:120]})") from None
    return h


def _num(x):
    return None if x is None else float(x)


def _read_folder(folder: Path) -> tuple[dict, list]:
    """(the run's row, [(record row, coefficient rows)]) of a result folder."""
    manifest_path = folder / "manifest.json"
    if not manifest_path.is_file():
        raise HistoryError(f"{folder}: no manifest.json; not an mcal result folder")
    raw = manifest_path.read_bytes()
    manifest = json.loads(raw)
    run_info = manifest.get("run") or {}
    command = run_info.get("command")
    if command not in RESULTS:
        raise HistoryError(
            f"{folder}: a result of mcal {command or '?'}; the history holds calibrate and "
            "infer results"
        )
    path = folder / RESULTS[command]
    if not path.is_file():
        raise HistoryError(f"{folder}: {RESULTS[command]} is missing (the manifest names it)")
    doc = json.loads(path.read_text(encoding="utf-8"))
    created = (doc.get("run_info") or {}).get("created_utc")
    run = {
        "manifest_sha256": hashlib.sha256(raw).hexdigest(),
        "command": command,
        "name": doc.get("name"),
        "config_sha256": doc.get("config_sha256"),
        "created_utc": created,
        "folder": str(folder),
    }
    session = (created or "")[:10] or None
    lab = doc.get("lab") or {}
    records = []
    for serial, u in (doc.get("units") or {}).items():
        if command == "calibrate":
            rec, coefficients = _calibration_record(u)
        else:
            rec, coefficients = _verdict_record(u)
        # the input's table and session columns (infer's pool, calibrate's own fields)
        where = {**{k: u.get(k) for k in ("table", "session") if u.get(k)}, **(u.get("pool") or {})}
        rec.update(
            unit=serial,
            turntable=where.get("table", lab.get("turntable")),
            station=lab.get("station"),
            session=where.get("session", session),
            time_utc=created,
        )
        records.append((rec, coefficients))
    return run, records


def _coefficient_rows(coefficients: dict, value_key: str) -> list[dict]:
    """The coefficient rows of a record: name, the value under ``value_key``, U and u_c."""
    return [
        {"name": n, "value": _num(c.get(value_key)), "U": _num(c.get("U")), "u_c": _num(c.get("u"))}
        for n, c in coefficients.items()
    ]


def _calibration_record(u: dict) -> tuple[dict, list]:
    decision = u.get("decision") or {}
    verdict = u.get("verdict") or {}
    tilt = u.get("tilt") or {}
    rec = {
        "status": u.get("status"),
        "decision": decision.get("statement"),
        "verdict": verdict.get("verdict"),
        "p_table_beyond": _num(verdict.get("p_tilt_beyond_spec")),
        "tilt_alpha": _num(tilt.get("alpha")),
        "u_tilt_alpha": _num(tilt.get("u_alpha")),
        "tilt_beta": _num(tilt.get("beta")),
        "u_tilt_beta": _num(tilt.get("u_beta")),
        "conforms": decision.get("conforms"),
    }
    both = {**(u.get("coefficients") or {}), **(u.get("terms") or {})}
    return rec, _coefficient_rows(both, "value")


def _verdict_record(u: dict) -> tuple[dict, list]:
    tilt = u.get("tilt") or {}
    alpha, beta = tilt.get("alpha_arcsec") or {}, tilt.get("beta_arcsec") or {}
    rec = {
        "status": "valid",
        "decision": None,
        "verdict": u.get("verdict"),
        "p_table_beyond": _num(u.get("p_tilt_beyond_spec")),
        "tilt_alpha": _num(alpha.get("median")),
        "u_tilt_alpha": _num(alpha.get("sd")),
        "tilt_beta": _num(beta.get("median")),
        "u_tilt_beta": _num(beta.get("sd")),
        "conforms": None,  # attribution's measured coefficients: no conformity of its own
    }
    return rec, _coefficient_rows(u.get("coefficients") or {}, "measured")


def result_folders(root: str | Path) -> list[Path]:
    """Every folder under a root (itself included) whose manifest names a
    calibrate or infer run.

    Parameters
    ----------
    root : str or Path
        The folder to search.

    Returns
    -------
    list of Path
        In path order.
    """
    root = Path(root)
    if not root.is_dir():
        raise HistoryError(f"{root}: not a folder")
    out = []
    for m in sorted(root.rglob("manifest.json")):
        try:
            command = (json.loads(m.read_text(encoding="utf-8")).get("run") or {}).get("command")
        except (OSError, ValueError):
            continue
        if command in RESULTS:
            out.append(m.parent)
    return out


__all__ = [
    "HistoryError",
    "History",
    "LOCK_WAIT_S",
    "MIGRATIONS",
    "SCHEMA_VERSION",
    "make_engine",
    "open_history",
    "result_folders",
]
