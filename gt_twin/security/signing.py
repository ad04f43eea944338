"""Ed25519 signatures of calibration records, key files, and the record's identity.

A signed record is the usual calibration record (YAML) with two more top-level keys:

* ``identity``: ``{unit_id, engine}`` -- the unit it was calibrated for and the engine
  data it was fitted with (:func:`engine_identity`, a SHA-256 of the engine config's data);
* ``signature``: ``{algorithm: ed25519, key_id, value}`` -- the signature (base64) of
  :func:`canonical_bytes` of every other key.

The canonical form is the record as plain JSON data (:func:`gt_twin.jsonio.to_jsonable`)
serialised with sorted keys, no spaces, UTF-8, behind a domain-separation prefix, so the
signature does not depend on YAML formatting, key order or comments, and it survives the
YAML round trip of :func:`gt_twin.calibration.calibrate.write_record`. An unsigned record
(every record before 0.3) still loads where no signature is required (the lab profile).

Key files: the private key is PKCS#8 PEM, created with mode 0600 and refused when group or
others may read it; the public key is one line ``ed25519:<base64 of the 32 raw bytes>``,
the form the twin's ``trusted_public_key`` parameter takes.
"""

from __future__ import annotations

import base64
import binascii
import datetime as dt
import hashlib
import json
import os
import stat
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from gt_twin.errors import ConfigError, GtTwinError
from gt_twin.jsonio import to_jsonable

ALGORITHM = "ed25519"
KEY_PREFIX = "ed25519:"
DOMAIN = b"gt_twin calibration record v1\n"  # signed bytes = DOMAIN + canonical JSON
UNSIGNED_KEYS = ("signature",)  # keys outside the signed content
PRIVATE_MODE = 0o600
PUBLIC_MODE = 0o644


class RecordRefusedError(GtTwinError):
    """A calibration record the twin must not apply; the message says why (one line)."""


def _crypto() -> Any:
    try:
        from cryptography.hazmat.primitives.asymmetric import ed25519
    except ImportError as exc:  # pragma: no cover - install_requires has it
        raise ConfigError("signed calibration records need the 'cryptography' package "
                          "(pip install cryptography)") from exc
    return ed25519


# ---------------------------------------------------------------------------- keys
def public_key_text(public_key: Any) -> str:
    """``ed25519:<base64>`` of an Ed25519 public key."""
    from cryptography.hazmat.primitives import serialization

    raw = public_key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return KEY_PREFIX + base64.b64encode(raw).decode("ascii")


def key_id(public_key: Any) -> str:
    """Short fingerprint of a public key: the first 16 hex digits of SHA-256 of its bytes."""
    raw = base64.b64decode(public_key_text(public_key)[len(KEY_PREFIX):])
    return hashlib.sha256(raw).hexdigest()[:16]


def parse_public_key(text: str) -> Any:
    """An Ed25519 public key from ``ed25519:<base64>`` (ConfigError, one line, otherwise)."""
    ed25519 = _crypto()
    s = str(text).strip()
    if not s.startswith(KEY_PREFIX):
        raise ConfigError(f"public key {s[:40]!r}: expected 'ed25519:<base64>' (the line "
                          "`gt-twin keygen` writes into <name>.pub)")
    try:
        raw = base64.b64decode(s[len(KEY_PREFIX):], validate=True)
        return ed25519.Ed25519PublicKey.from_public_bytes(raw)
    except (binascii.Error, ValueError) as exc:
        raise ConfigError(f"public key {s[:40]!r}: not 32 bytes of base64 ({exc})") from exc


def generate_keypair(out_dir: str | os.PathLike[str], name: str = "calibrator"
                     ) -> tuple[Path, Path, str]:
    """Write ``<out_dir>/<name>.key`` (mode 0600) and ``<name>.pub``; refuses to overwrite.

    Returns (private key path, public key path, public key text).
    """
    from cryptography.hazmat.primitives import serialization

    ed25519 = _crypto()
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    priv_path, pub_path = d / f"{name}.key", d / f"{name}.pub"
    for p in (priv_path, pub_path):
        if p.exists():
            raise ConfigError(f"{p} exists; not overwritten (remove it or choose --name)")
    key = ed25519.Ed25519PrivateKey.generate()
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                            serialization.NoEncryption())
    fd = os.open(priv_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, PRIVATE_MODE)
    try:
        os.fchmod(fd, PRIVATE_MODE)  # whatever the umask
        os.write(fd, pem)
        os.fsync(fd)
    finally:
        os.close(fd)
    text = public_key_text(key.public_key())
    pub_path.write_text(text + "\n")
    os.chmod(pub_path, PUBLIC_MODE)
    return priv_path, pub_path, text


def load_private_key(path: str | os.PathLike[str]) -> Any:
    """The Ed25519 private key of a PEM file that only its owner may read.

    ConfigError (one line) when the file is missing, readable by group or others, not PEM
    or not an Ed25519 key.
    """
    from cryptography.hazmat.primitives import serialization

    ed25519 = _crypto()
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise ConfigError(f"signing key {p}: cannot read ({exc.strerror or exc})") from exc
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConfigError(f"signing key {p}: mode {stat.S_IMODE(st.st_mode):04o} lets group "
                          f"or others read it; refused (chmod 600 {p})")
    try:
        key = serialization.load_pem_private_key(p.read_bytes(), password=None)
    except (OSError, ValueError, TypeError) as exc:
        raise ConfigError(f"signing key {p}: not an unencrypted PEM private key "
                          f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
                          ) from exc
    if not isinstance(key, ed25519.Ed25519PrivateKey):
        raise ConfigError(f"signing key {p}: a {type(key).__name__}, not an Ed25519 key")
    return key


# ---------------------------------------------------------------------------- identity
def engine_identity(engine_config: str | os.PathLike[str] | Mapping[str, Any] | None = None
                    ) -> str:
    """``sha256:<16 hex>`` of the engine config's data (comments and layout do not count);
    ``engine_config`` a path, '' / None for the packaged pg9171e.yaml, or the parsed mapping."""
    if isinstance(engine_config, Mapping):
        data: Any = engine_config
    else:
        from gt_twin.model.engine import config_path

        p = config_path(engine_config or None)
        try:
            data = yaml.safe_load(Path(p).read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError(f"engine config {p}: cannot read ({exc})") from exc
    digest = hashlib.sha256(_canonical_json(data)).hexdigest()
    return f"sha256:{digest[:16]}"


def identity(unit_id: str, engine_config: Any = None) -> dict[str, str]:
    """The ``identity`` block of a record for ``unit_id`` and the given engine config."""
    if not str(unit_id).strip():
        raise ConfigError("a signed record needs a unit id (the twin's unit_id, e.g. unit1)")
    return {"unit_id": str(unit_id).strip(), "engine": engine_identity(engine_config)}


# ---------------------------------------------------------------------------- sign / verify
def _canonical_json(data: Any) -> bytes:
    return json.dumps(to_jsonable(data), sort_keys=True, separators=(",", ":"),
                      ensure_ascii=False, allow_nan=False).encode("utf-8")


def canonical_bytes(record: Mapping[str, Any]) -> bytes:
    """The bytes a record's signature covers: every key but ``signature``, canonical JSON."""
    return DOMAIN + _canonical_json({k: v for k, v in record.items()
                                     if k not in UNSIGNED_KEYS})


def sign_record(record: Mapping[str, Any], private_key: Any) -> dict[str, Any]:
    """A copy of ``record`` (plain JSON data) with its ``signature`` block."""
    data = to_jsonable(dict(record))
    data.pop("signature", None)
    sig = private_key.sign(canonical_bytes(data))
    data["signature"] = {"algorithm": ALGORITHM, "key_id": key_id(private_key.public_key()),
                         "value": base64.b64encode(sig).decode("ascii")}
    return data


def verify_signature(record: Mapping[str, Any], public_key: Any) -> str:
    """The record's key id when its signature is valid for ``public_key``; RecordRefusedError
    (one line) when it is missing, malformed, by another key or the content was changed."""
    from cryptography.exceptions import InvalidSignature

    sig = record.get("signature")
    if not isinstance(sig, Mapping):
        raise RecordRefusedError("record is not signed (no 'signature' block)")
    if sig.get("algorithm") != ALGORITHM:
        raise RecordRefusedError(f"signature algorithm {sig.get('algorithm')!r}: only "
                            f"{ALGORITHM} is accepted")
    want = key_id(public_key)
    if sig.get("key_id") != want:
        raise RecordRefusedError(f"signed by another key (key_id {sig.get('key_id')!r}, trusted "
                            f"{want})")
    try:
        raw = base64.b64decode(str(sig.get("value", "")), validate=True)
        public_key.verify(raw, canonical_bytes(record))
    except (binascii.Error, ValueError, InvalidSignature):
        raise RecordRefusedError(f"signature invalid for key {want}: the record was changed "
                            "after signing, or signed by another key") from None
    return want


# ---------------------------------------------------------------------------- records
def parse_record_text(text: str, what: str = "calibration_record") -> dict[str, Any]:
    """A record mapping from YAML text; RecordRefusedError (one line) when it is not one."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RecordRefusedError(f"{what}: not valid YAML ({first})") from None
    if not isinstance(data, dict) or not isinstance(data.get("factors"), dict):
        raise RecordRefusedError(f"{what}: not a calibration record (no 'factors' mapping)")
    return data


def read_record(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A record mapping from a file (RecordRefusedError, one line, when unreadable)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordRefusedError(f"{path}: cannot read ({exc})") from None
    return parse_record_text(text, str(path))


def _created(record: Mapping[str, Any]) -> float | None:
    for key in ("created", "time_utc"):
        v = record.get(key)
        if isinstance(v, dt.datetime):
            return v.timestamp()
        if isinstance(v, str):
            try:
                return dt.datetime.fromisoformat(v.replace("Z", "+00:00")).timestamp()
            except ValueError:
                continue
    return None


def _iso(t: float) -> str:
    return dt.datetime.fromtimestamp(t, dt.timezone.utc).isoformat(timespec="seconds")


@dataclass
class RecordPolicy:
    """What a record must satisfy before the twin applies it.

    ``public_key`` None: signatures are not checked (the lab profile without a trusted
    key); otherwise a record must carry a valid signature of that key. ``unit_id`` /
    ``engine``: the record's ``identity`` must name them (checked whenever the record has
    an identity, and required when signatures are). A record older than the last one
    accepted (its ``created`` stamp) is refused as a replay.
    """

    public_key: Any = None
    unit_id: str = ""
    engine: str = ""
    last_created: float | None = None

    @property
    def signed(self) -> bool:
        return self.public_key is not None

    def check(self, record: Mapping[str, Any]) -> str:
        """'' or the key id when ``record`` may be applied; RecordRefusedError with the reason."""
        kid = verify_signature(record, self.public_key) if self.signed else ""
        ident = record.get("identity")
        if ident is None and self.signed:
            raise RecordRefusedError("signed record has no 'identity' (unit_id, engine)")
        if ident is not None:
            if not isinstance(ident, Mapping):
                raise RecordRefusedError("record 'identity' is not a mapping")
            unit = str(ident.get("unit_id", ""))
            if self.unit_id and unit != self.unit_id:
                raise RecordRefusedError(f"record is for unit {unit!r}, this twin is unit "
                                    f"{self.unit_id!r}")
            eng = str(ident.get("engine", ""))
            if self.engine and eng != self.engine:
                raise RecordRefusedError(f"record was fitted with engine data {eng!r}, this twin "
                                    f"runs {self.engine!r} (another engine_config)")
        created = _created(record)
        if self.signed and created is None:
            raise RecordRefusedError("signed record has no 'created' time stamp")
        if (self.last_created is not None and created is not None
                and created < self.last_created):
            raise RecordRefusedError(f"record created {_iso(created)} is older than the one in "
                                f"use ({_iso(self.last_created)}): refused as a replay")
        return kid

    def accepted(self, record: Mapping[str, Any]) -> None:
        """Remember an applied record's time stamp (later records must not be older)."""
        created = _created(record)
        if created is not None:
            self.last_created = max(created, self.last_created or created)


def verified_calibration(record: Mapping[str, Any], policy: RecordPolicy, source: str
                         ) -> tuple[Any, Any, str]:
    """(factors, CalibrationInfo, key id) of a record that passes ``policy``; RecordRefusedError
    (one line) when the checks fail or its factors are invalid."""
    from gt_twin.twin.factors import calibration_from_data

    kid = policy.check(record)
    try:
        factors, info = calibration_from_data(dict(record), source)
    except (GtTwinError, ValueError, TypeError) as exc:
        raise RecordRefusedError(f"{source}: {' '.join(str(exc).split())}") from None
    return factors, info, kid
