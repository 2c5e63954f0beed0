"""A small checker of the ABB RAPID syntax that hubopt writes (tests only): module and procedure structure,
declarations of robtarget / speeddata / tooldata / wobjdata / loaddata / fcboxvol with well-formed aggregates,
unit quaternions, move instructions whose arguments are all declared, the few other statements hubopt writes,
and (:func:`force_control_order`) the order of the Force Control instructions."""
from __future__ import annotations

import re

IDENT = r"[A-Za-z][A-Za-z0-9_]{0,31}"
NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
DECL = re.compile(rf"^(CONST|PERS|VAR)\s+(robtarget|speeddata|tooldata|wobjdata|loaddata|fcboxvol)\s+({IDENT})"
                  r"\s*:=\s*(.+);$")
MOVE = re.compile(r"^(MoveL|MoveJ|FCPressL|FCPress1LStart|FCPressEnd)\s+(.+);$")
ZONE = re.compile(r"^(fine|z\d+)$")


def _aggregate(text: str):
    """Parse a RAPID aggregate [..] of numbers, strings, booleans and aggregates into nested lists."""
    pos = 0

    def value():
        nonlocal pos
        if text[pos] == "[":
            pos += 1
            items = []
            while True:
                items.append(value())
                if text[pos] == ",":
                    pos += 1
                elif text[pos] == "]":
                    pos += 1
                    return items
                else:
                    raise ValueError(f"expected ',' or ']' at {pos}")
        m = re.match(rf'{NUM}|TRUE|FALSE|"[^"]*"', text[pos:])
        if not m:
            raise ValueError(f"bad value at {pos}: {text[pos:pos + 20]!r}")
        pos += m.end()
        tok = m.group(0)
        return tok if tok in ("TRUE", "FALSE") or tok.startswith('"') else float(tok)
    out = value()
    if pos != len(text):
        raise ValueError(f"trailing text at {pos}")
    return out


def _shape(v):
    return [_shape(x) for x in v] if isinstance(v, list) else "n" if isinstance(v, float) else "o"


SHAPES = {"robtarget": [["n"] * 3, ["n"] * 4, ["n"] * 4, ["n"] * 6], "speeddata": ["n"] * 4,
          "loaddata": ["n", ["n"] * 3, ["n"] * 4, "n", "n", "n"],
          "tooldata": ["o", [["n"] * 3, ["n"] * 4], ["n", ["n"] * 3, ["n"] * 4, "n", "n", "n"]],
          "wobjdata": ["o", "o", "o", [["n"] * 3, ["n"] * 4], [["n"] * 3, ["n"] * 4]], "fcboxvol": ["n"] * 6}
OPTIONAL = rf"\\{IDENT}:={NUM}"
STATEMENTS = [re.compile(p) for p in (
    r"^Conf[LJ]\\(On|Off);$", r"^WaitTime \\InPos, \d+(\.\d+)?;$", r"^FCDeact;$", r"^EXIT;$",
    r'^TPWrite "[^"]{0,80}";$', rf"^FCSupvForce( {OPTIONAL})+;$")]


def check_rapid(text: str) -> list[str]:
    """Errors found in a RAPID module's text (empty: it parses)."""
    errors: list[str] = []
    declared: dict[str, str] = {}
    state = "start"
    for no, raw in enumerate(text.splitlines(), 1):
        line = raw.split("!", 1)[0].strip() if not raw.strip().startswith("!") else ""
        if not line:
            continue
        if state == "start":
            if not re.fullmatch(rf"MODULE\s+{IDENT}", line):
                errors.append(f"line {no}: expected MODULE <name>")
            state = "module"
            continue
        if line == "ENDMODULE":
            if state != "module":
                errors.append(f"line {no}: ENDMODULE inside a PROC")
            state = "end"
            continue
        if state == "end":
            errors.append(f"line {no}: text after ENDMODULE")
            continue
        if re.fullmatch(rf"PROC\s+{IDENT}\(\)", line):
            if state != "module":
                errors.append(f"line {no}: nested PROC")
            state = "proc"
            continue
        if line == "ENDPROC":
            if state != "proc":
                errors.append(f"line {no}: ENDPROC without PROC")
            state = "module"
            continue
        m = DECL.match(line)
        if m:
            if state != "module":
                errors.append(f"line {no}: declaration inside a PROC")
            kind, name, value = m.group(2), m.group(3), m.group(4)
            if name in declared:
                errors.append(f"line {no}: {name} declared twice")
            declared[name] = kind
            try:
                agg = _aggregate(value.replace(" ", ""))
            except (ValueError, IndexError) as exc:
                errors.append(f"line {no}: bad {kind} value ({exc})")
                continue
            if kind in SHAPES and _shape(agg) != SHAPES[kind]:
                errors.append(f"line {no}: {kind} {name} has the wrong shape")
            elif kind == "robtarget" and abs(sum(x * x for x in agg[1]) - 1.0) > 1e-4:
                errors.append(f"line {no}: robtarget {name} has a quaternion that is not a unit one")
            elif kind == "speeddata" and not agg[0] > 0:
                errors.append(f"line {no}: speeddata {name} has no positive speed")
            continue
        m = re.fullmatch(rf"FCCalib ({IDENT});|FCSupvPos \\Box:=({IDENT});", line)
        if m:
            name, kind = (m.group(1), "loaddata") if m.group(1) else (m.group(2), "fcboxvol")
            if declared.get(name) != kind:
                errors.append(f"line {no}: {name} is not a declared {kind}")
            if state != "proc":
                errors.append(f"line {no}: instruction outside a PROC")
            continue
        if any(p.match(line) for p in STATEMENTS):
            if state != "proc":
                errors.append(f"line {no}: instruction outside a PROC")
            continue
        m = MOVE.match(line)
        if m:
            if state != "proc":
                errors.append(f"line {no}: instruction outside a PROC")
            instr = m.group(1)
            args = [a.strip() for a in re.split(r",(?![^\[]*\])", m.group(2))]
            wobj = None
            if "\\WObj:=" in args[-1]:
                args[-1], wobj = args[-1].split("\\WObj:=")
            target, speed, tool = args[0], args[1], args[-1].strip()
            if declared.get(target) != "robtarget":
                errors.append(f"line {no}: {target} is not a declared robtarget")
            if not (declared.get(speed) == "speeddata" or re.fullmatch(r"v\d+", speed)):
                errors.append(f"line {no}: {speed} is not a speeddata")
            if declared.get(tool) != "tooldata":
                errors.append(f"line {no}: {tool} is not a declared tooldata")
            if wobj is not None and declared.get(wobj.strip()) != "wobjdata":
                errors.append(f"line {no}: {wobj} is not a declared wobjdata")
            if instr in ("MoveL", "MoveJ") and (len(args) != 4 or not ZONE.match(args[2])):
                errors.append(f"line {no}: {instr} needs target, speed, zone, tool")
            continue
        errors.append(f"line {no}: not a statement this checker knows: {line[:60]!r}")
    if state != "end":
        errors.append("the module does not end with ENDMODULE")
    return errors


def force_control_order(text: str) -> list[str]:
    """Errors in the order of the Force Control instructions of a module's main: FCCalib once, before the first
    pressure move; each FCPress1LStart preceded by FCSupvForce and FCSupvPos since the last FCDeact, followed by
    FCPressL moves only, then FCPressEnd and at once FCDeact; no pressure move outside such a block, and no
    other move inside one."""
    errors: list[str] = []
    calibrated, supervised, state = 0, set(), "free"
    for no, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("!"):
            continue
        word = re.split(r"[\s\\;]", line, maxsplit=1)[0]
        if word == "FCCalib":
            calibrated += 1
            if state != "free":
                errors.append(f"line {no}: FCCalib inside a force-control block")
        elif word in ("FCSupvForce", "FCSupvPos"):
            supervised.add(word)
        elif word == "FCPress1LStart":
            if not calibrated:
                errors.append(f"line {no}: FCPress1LStart before FCCalib")
            if supervised != {"FCSupvForce", "FCSupvPos"}:
                errors.append(f"line {no}: FCPress1LStart without FCSupvForce and FCSupvPos before it")
            if state != "free":
                errors.append(f"line {no}: FCPress1LStart inside a force-control block")
            state = "pressing"
        elif word == "FCPressL":
            if state != "pressing":
                errors.append(f"line {no}: FCPressL outside a force-control block")
        elif word == "FCPressEnd":
            if state != "pressing":
                errors.append(f"line {no}: FCPressEnd without FCPress1LStart")
            state = "ending"
        elif word == "FCDeact":
            if state != "ending":
                errors.append(f"line {no}: FCDeact not right after FCPressEnd")
            state, supervised = "free", set()
        elif word in ("MoveL", "MoveJ"):
            if state != "free":
                errors.append(f"line {no}: {word} inside a force-control block")
        elif state == "ending":
            errors.append(f"line {no}: {word} between FCPressEnd and FCDeact")
    if state != "free":
        errors.append("the module ends inside a force-control block")
    if calibrated > 1:
        errors.append(f"FCCalib {calibrated} times")
    return errors
