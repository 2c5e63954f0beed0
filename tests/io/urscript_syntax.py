"""A small checker of the URScript that hubopt writes (tests only): one ``def name():`` ... ``end`` program,
each line a statement this checker knows with well-formed pose and joint literals, and (:func:`force_mode_order`)
the order of the force-mode instructions."""
from __future__ import annotations

import re

NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
POSE = rf"p\[{NUM}(?:,{NUM}){{5}}\]"
VEC6 = rf"\[{NUM}(?:,{NUM}){{5}}\]"
VEC3 = rf"\[{NUM}(?:,{NUM}){{2}}\]"
MOVE_ARGS = rf"a={NUM}, v={NUM}"
STATEMENTS = [re.compile(p) for p in (
    rf"^set_tcp\({POSE}\)$", rf"^set_payload\({NUM}, {VEC3}\)$", rf"^wheel = {POSE}$",
    rf"^movej\({VEC6}, {MOVE_ARGS}\)$", rf"^movej\(get_inverse_kin\(pose_trans\(wheel, {POSE}\)\), {MOVE_ARGS}\)$",
    rf"^movel\(pose_trans\(wheel, {POSE}\), {MOVE_ARGS}, r={NUM}\)$",
    rf"^force_mode\(pose_trans\(wheel, {POSE}\), \[[01](?:,[01]){{5}}\], {VEC6}, [123], {VEC6}\)$",
    r"^end_force_mode\(\)$", r"^zero_ftsensor\(\)$", rf"^sleep\({NUM}\)$", r'^textmsg\("[^"]*"\)$', r"^halt$")]


def check_urscript(text: str) -> list[str]:
    """Errors found in a URScript program's text (empty: it parses)."""
    errors: list[str] = []
    lines = [(no, raw) for no, raw in enumerate(text.splitlines(), 1) if raw.strip() and
             not raw.strip().startswith("#")]
    if not lines or not re.fullmatch(r"def [A-Za-z_][A-Za-z0-9_]*\(\):", lines[0][1]):
        return ["the program does not start with def <name>():"]
    if lines[-1][1] != "end":
        errors.append("the program does not end with end")
    for no, raw in lines[1:-1]:
        if not raw.startswith("  "):
            errors.append(f"line {no}: not indented inside the program")
        line = raw.strip()
        if not any(p.match(line) for p in STATEMENTS):
            errors.append(f"line {no}: not a statement this checker knows: {line[:60]!r}")
        for m in re.finditer(rf"p\[({NUM}(?:,{NUM}){{5}})\]", line):
            rv = [float(v) for v in m.group(1).split(",")[3:]]
            if sum(v * v for v in rv) ** 0.5 > 3.1416 + 1e-6:
                errors.append(f"line {no}: a rotation vector longer than pi")
        m = re.search(rf"v=({NUM})", line)
        if m and not float(m.group(1)) > 0:
            errors.append(f"line {no}: a move without a positive speed")
    return errors


def force_mode_order(text: str) -> list[str]:
    """Errors in the order of the force-mode instructions: the sensor zeroed once before the first force_mode;
    each force_mode ended by end_force_mode before the next one, with only movel moves between; none open at the
    end."""
    errors: list[str] = []
    zeroed, inside = 0, False
    for no, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if line.startswith("zero_ftsensor"):
            zeroed += 1
            if inside:
                errors.append(f"line {no}: zero_ftsensor in force mode")
        elif line.startswith("force_mode("):
            if not zeroed:
                errors.append(f"line {no}: force_mode before zero_ftsensor")
            if inside:
                errors.append(f"line {no}: force_mode inside force mode")
            inside = True
        elif line.startswith("end_force_mode"):
            if not inside:
                errors.append(f"line {no}: end_force_mode without force_mode")
            inside = False
        elif line.startswith("movej") and inside:
            errors.append(f"line {no}: movej in force mode")
    if inside:
        errors.append("the program ends in force mode")
    if zeroed > 1:
        errors.append(f"zero_ftsensor {zeroed} times")
    return errors
