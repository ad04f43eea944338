"""The SROS2 policy file (sros2/policy.xml): a structural check and what it allows (ROS-free).

:func:`policy_problems` checks a policy against the structure of the SROS2 policy schema,
version 0.2.0 (ros2/sros2 ``sros2/policy/schemas/policy.xsd``): element nesting and
cardinality, required attributes, ALLOW / DENY qualifiers, no unknown element or
attribute. It is not an XSD validator: on a ROS 2 install with sros2, ``ros2 security
create_permission`` validates against the schema itself. :func:`allowed` resolves a
profile's names as SROS2 does (relative: in the profile's ns; ``~/x``: ``<ns>/<node>/x``).
"""

from __future__ import annotations

import fnmatch
import xml.etree.ElementTree as ET
from pathlib import Path

VERSION = "0.2.0"
QUALIFIERS = ("ALLOW", "DENY")
XML_BASE = "{http://www.w3.org/XML/1998/namespace}base"
# list element -> (item element, its two rule attributes)
LISTS = {"topics": ("topic", ("publish", "subscribe")),
         "services": ("service", ("reply", "request")),
         "actions": ("action", ("call", "execute"))}


def _attrs(el: ET.Element, allowed: set[str], required: set[str], where: str) -> list[str]:
    out = [f"{where}: missing attribute {a!r}" for a in sorted(required - set(el.attrib))]
    out += [f"{where}: unknown attribute {a!r}" for a in sorted(set(el.attrib) - allowed)]
    return out


def policy_problems(path: str | Path) -> list[str]:
    """Every way ``path`` departs from the SROS2 policy schema's structure ([] = none)."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        return [f"{path}: not well-formed XML ({exc})"]
    return policy_problems_of(root)


def policy_problems_of(root: ET.Element) -> list[str]:
    """:func:`policy_problems` of a parsed policy (its root element)."""
    out: list[str] = []
    if root.tag != "policy":
        return [f"root element {root.tag!r}, expected 'policy'"]
    out += _attrs(root, {"version"}, {"version"}, "policy")
    if root.get("version", VERSION) != VERSION:
        out.append(f"policy version {root.get('version')!r}, the schema fixes {VERSION!r}")
    kids = list(root)
    if [k.tag for k in kids] != ["enclaves"]:
        out.append(f"policy: children {[k.tag for k in kids]}, expected exactly ['enclaves']")
    for enclaves in root.findall("enclaves"):
        if not len(enclaves) or any(e.tag != "enclave" for e in enclaves):
            out.append("enclaves: needs one or more 'enclave' and nothing else")
        for enc in enclaves.findall("enclave"):
            where = f"enclave {enc.get('path')!r}"
            out += _attrs(enc, {"path"}, {"path"}, where)
            if not len(enc) or any(e.tag != "profiles" for e in enc):
                out.append(f"{where}: needs one or more 'profiles' and nothing else")
            for profiles in enc.findall("profiles"):
                out += _attrs(profiles, {"type"}, set(), f"{where} profiles")
                tags = [e.tag for e in profiles]
                n_prof = len(tags) - (1 if tags and tags[-1] == "metadata" else 0)
                if n_prof < 1 or any(t != "profile" for t in tags[:n_prof]):
                    out.append(f"{where}: 'profiles' needs one or more 'profile', then at "
                               "most one 'metadata'")
                for prof in profiles.findall("profile"):
                    out += _profile_problems(prof, where)
    return out


def _profile_problems(prof: ET.Element, where: str) -> list[str]:
    w = f"{where} profile {prof.get('ns')}/{prof.get('node')}"
    out = _attrs(prof, {"ns", "node", XML_BASE}, {"ns", "node"}, w)
    for lst in prof:
        if lst.tag not in LISTS:
            out.append(f"{w}: unknown element {lst.tag!r} (topics | services | actions)")
            continue
        item, rules = LISTS[lst.tag]
        out += _attrs(lst, {*rules, XML_BASE}, set(), f"{w} {lst.tag}")
        for r in rules:
            if r in lst.attrib and lst.get(r) not in QUALIFIERS:
                out.append(f"{w} {lst.tag}: {r}={lst.get(r)!r}, expected ALLOW or DENY")
        if not len(lst) or any(e.tag != item for e in lst):
            out.append(f"{w} {lst.tag}: needs one or more '{item}' and nothing else")
        for e in lst:
            if e.attrib or len(e) or not (e.text or "").strip():
                out.append(f"{w} {lst.tag}: every '{item}' is a non-empty name, no "
                           "attributes or children")
    return out


def resolve(name: str, ns: str, node: str) -> str:
    """A policy name as a fully qualified ROS name."""
    ns = "/" + ns.strip("/") if ns.strip("/") else ""
    if name.startswith("/"):
        return name
    if name.startswith("~/"):
        return f"{ns}/{node}/{name[2:]}"
    return f"{ns}/{name}"


def allowed(path: str | Path) -> dict[tuple[str, str], dict[str, set[str]]]:
    """{(ns, node): {rule: fully qualified names ALLOWed}} (rule: publish, subscribe,
    reply, request, call, execute); DENY entries are left out."""
    out: dict[tuple[str, str], dict[str, set[str]]] = {}
    for prof in ET.parse(path).getroot().iter("profile"):
        ns, node = prof.get("ns", "/"), prof.get("node", "")
        rules = out.setdefault(("/" + ns.strip("/"), node), {})
        for lst in prof:
            item, kinds = LISTS.get(lst.tag, ("", ()))
            for r in kinds:
                if lst.get(r) == "ALLOW":
                    rules.setdefault(r, set()).update(
                        resolve((e.text or "").strip(), ns, node) for e in lst.iter(item))
    return out


def permits(names: set[str], name: str) -> bool:
    """Whether ``name`` matches an allowed name (SROS2 names may hold fnmatch wildcards)."""
    return any(fnmatch.fnmatchcase(name, n) for n in names)
