"""A small checker of the ABB RAPID syntax that hubopt writes (tests only): module and procedure structure,
declarations of robtarget / speeddata / tooldata / wobjdata with well-formed aggregates, unit quaternions,
and move instructions whose arguments are all declared."""
from __future__ import annotations

import re

IDENT = r"[A-Za-z][A-Za-z0-9_]{0,31}"
NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
DECL = re.compile(rf"^(CONST|PERS|VAR)\s+(robtarget|speeddata|tooldata|wobjdata)\s+({IDENT})\s*:=\s*(.+);$")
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


SHAPES = {"robtarget": [["n"] * 3, ["n"] * 4, ["n"] * 4, ["n"] * 6], "speeddata": ["n"] * 4}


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
