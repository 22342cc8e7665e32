"""Installing an extra must not silently downgrade (or remove) what is already installed.

    python .ci/versions_kept.py snapshot BEFORE.json          # after the test command's install
    pip install -e ".[video]"
    python .ci/versions_kept.py check BEFORE.json [--allow NAME=WHY ...]

``check`` exits 1, naming every distribution of the snapshot that is now older or gone, unless it
is allowed with the reason the README gives (an announced change, e.g. the ``benchmarl`` extra's
``torchrl<0.12``). Upgrades and new distributions are fine. Versions come from
``importlib.metadata`` of the running interpreter (what ``pip freeze`` lists).
"""

from __future__ import annotations

import argparse
import json
import sys
from importlib.metadata import distributions

from packaging.version import InvalidVersion, Version


def installed() -> dict[str, str]:
    """``normalised name -> version`` of every installed distribution."""
    out = {}
    for d in distributions():
        name = (d.metadata["Name"] or "").lower().replace("_", "-")
        if name:
            out[name] = d.version
    return out


def _older(now: str, before: str) -> bool:
    try:
        return Version(now) < Version(before)
    except InvalidVersion:
        return now != before


def changes(before: dict[str, str], now: dict[str, str]) -> list[tuple[str, str, str | None]]:
    """``(name, version before, version now or None)`` of every downgraded or removed distribution."""
    out = []
    for name, v in sorted(before.items()):
        w = now.get(name)
        if w is None or _older(w, v):
            out.append((name, v, w))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("snapshot", help="write the installed versions")
    s.add_argument("out")
    c = sub.add_parser("check", help="fail on a downgrade or removal since the snapshot")
    c.add_argument("snapshot")
    c.add_argument("--allow", action="append", default=[], metavar="NAME=WHY",
                   help="an announced change (the README says why), repeatable")
    c.add_argument("--what", default="this install", help="what was installed (for the message)")
    args = p.parse_args(argv)
    if args.cmd == "snapshot":
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump(installed(), fh, indent=1, sort_keys=True)
        return 0
    with open(args.snapshot, encoding="utf-8") as fh:
        before = json.load(fh)
    allowed = {}
    for a in args.allow:
        name, _, why = a.partition("=")
        allowed[name.lower().replace("_", "-")] = why or "announced"
    bad, ok = [], []
    for name, v, w in changes(before, installed()):
        (ok if name in allowed else bad).append(f"{name} {v} -> {w or 'removed'}"
                                                + (f" (announced: {allowed[name]})" if name in allowed else ""))
    for line in ok:
        print(f"versions_kept: {args.what}: {line}")
    if bad:
        print(f"versions_kept: {args.what} downgraded or removed what was installed, unannounced:\n  "
              + "\n  ".join(bad), file=sys.stderr)
        return 1
    print(f"versions_kept: {args.what}: no installed distribution downgraded or removed"
          + (" other than the announced ones" if ok else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
