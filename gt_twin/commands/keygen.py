"""``gt-twin keygen``: an Ed25519 key pair for signing calibration records (docs/security.md).

Writes ``<out>/<name>.key`` (PKCS#8 PEM, mode 0600: only the calibrator's account reads it)
and ``<out>/<name>.pub`` (one line ``ed25519:<base64>``: the twin's ``trusted_public_key``).
Existing files are never overwritten.
"""

from __future__ import annotations

import argparse

NAME = "keygen"
HELP = "make an Ed25519 key pair that signs calibration records (private key mode 0600)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="folder of the key files (created; mode 0700 is advisable)")
    parser.add_argument("--name", default="calibrator",
                        help="base name: <name>.key and <name>.pub")


def run(args: argparse.Namespace) -> dict:
    from gt_twin.security.signing import generate_keypair, key_id, parse_public_key

    priv, pub, text = generate_keypair(args.out, args.name)
    kid = key_id(parse_public_key(text))
    return {"private_key": str(priv), "public_key_file": str(pub), "public_key": text,
            "key_id": kid,
            "summary": f"private key {priv} (mode 0600; give it to calibrator_node's "
                       f"signing_key)\npublic key  {pub} (key id {kid}); twin_node:\n"
                       f"  -p trusted_public_key:={text}"}
