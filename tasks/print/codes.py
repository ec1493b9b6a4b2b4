"""Short printed codes for pieces: `H1` for head/top, `T` for a level of one piece, `H1.2` for a patch.

A level's code is the initials of its name's words (`striatum-left` -> `SL`), lengthened with the next
letters of its first word until no two levels share a code; a piece's code adds its index within its level
(order of first appearance) when the level has several pieces. Patches `<piece>.<k>` of a split piece share
the piece's code (edge numbers are unique per piece) and are named `<code>.<k>` on their fronts. Codes
depend on the piece names (and their order) alone, so the same net prints the same codes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from nestcraft.net import Piece
from nestcraft.netcheck import PATCH_NAME, split_groups


@dataclass(frozen=True)
class PieceCode:
    """The printed identity of one net piece (a patch of a split piece, or a whole piece)."""

    name: str  # the net piece's name, e.g. `head/top.2`
    piece: str  # the piece it belongs to, e.g. `head/top`
    level: str  # e.g. `head`
    code: str  # the piece's code, printed with every edge number, e.g. `H1`
    patch: int  # 1-based patch index of a split piece, 0 for a whole piece
    patches: int  # how many patches the piece has (1 when whole)

    @property
    def tag(self) -> str:
        """What the front names: the code, with `.k` for a patch."""
        return f"{self.code}.{self.patch}" if self.patch else self.code


def level_of(piece_name: str) -> str:
    """The level of a piece name `level` or `level/piece`."""
    return piece_name.split("/", 1)[0]


def _words(level: str) -> list[str]:
    words = [w for w in re.split(r"[^A-Za-z]+", level) if w]
    return words or ["P"]


def level_codes(levels: list[str]) -> dict[str, str]:
    """Unique letter codes per level (initials, the first word lengthened where two levels clash)."""
    unique = list(dict.fromkeys(levels))
    extra = dict.fromkeys(unique, 0)

    def code(level: str) -> str:
        words = _words(level)
        return (words[0][:1 + extra[level]] + "".join(w[0] for w in words[1:])).upper()

    for _ in range(64):
        codes = {lv: code(lv) for lv in unique}
        clash = [lv for lv in unique if list(codes.values()).count(codes[lv]) > 1]
        if not clash:
            return codes
        for lv in clash:
            if len(_words(lv)[0]) > 1 + extra[lv]:
                extra[lv] += 1
    codes = {lv: code(lv) for lv in unique}
    seen: dict[str, int] = {}
    for lv in unique:  # still clashing (identical letters): number the repeats with letters
        seen[codes[lv]] = seen.get(codes[lv], 0) + 1
        if seen[codes[lv]] > 1:
            codes[lv] += "X" * (seen[codes[lv]] - 1)
    return codes


def piece_codes(pieces: list[Piece]) -> dict[str, PieceCode]:
    """Net piece name -> its PieceCode, for every piece of a net."""
    groups = split_groups(pieces)
    bases = [PATCH_NAME.match(g[0].name)["base"] if len(g) > 1 else g[0].name for g in groups]
    codes = level_codes([level_of(b) for b in bases])
    per_level: dict[str, list[str]] = {}
    for b in bases:
        per_level.setdefault(level_of(b), []).append(b)
    out = {}
    for group, base in zip(groups, bases, strict=True):
        siblings = per_level[level_of(base)]
        code = codes[level_of(base)] + (str(siblings.index(base) + 1) if len(siblings) > 1 else "")
        for k, p in enumerate(group):
            out[p.name] = PieceCode(p.name, base, level_of(base), code, k + 1 if len(group) > 1 else 0, len(group))
    return out
