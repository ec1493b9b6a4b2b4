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
    """Words of a level name; a number is a word of its own (`chloroplast-2` -> chloroplast, 2)."""
    words = [w for w in re.findall(r"[A-Za-z]+|[0-9]+", level)]
    return words or ["P"]


def _kept(words: list[str], numbers: bool) -> list[str]:
    """The words a code is made of: all of them with `numbers`, else the words that are not numbers."""
    return [w for w in words if numbers or not w.isdigit()] or ["P"]


def _code(words: list[str], extra: int, numbers: bool) -> str:
    """Initials (numbers whole when `numbers`, else left out), the first word lengthened by `extra` letters."""
    kept = _kept(words, numbers)
    head = kept[0] if kept[0].isdigit() else kept[0][:1 + extra]
    return (head + "".join(w if w.isdigit() else w[0] for w in kept[1:])).upper()


def _with_index(code: str, index: int, count: int) -> str:
    """A piece's code: its level's, plus its index when the level has several pieces (after a `-` when the
    level's code ends in a number, so `C2-1` never reads as a level `C21`)."""
    if count <= 1:
        return code
    return f"{code}-{index}" if code[-1].isdigit() else f"{code}{index}"


def level_codes(levels: list[str], counts: dict[str, int] | None = None) -> dict[str, str]:
    """Unique codes per level: the initials of its words (`striatum-left` -> `SL`); where two clash, numbers
    in the name first (`chloroplast-2` -> `C2`), then the first word lengthened (`heart` -> `HEAR`). With
    `counts` (pieces per level) the pieces' codes are unique too: `cytoplasm/top` (`C1`) and a level
    `chloroplast-1` (`C1`) lengthen to `CY1` and `CH1`."""
    unique = list(dict.fromkeys(levels))
    counts = counts or {}
    extra = dict.fromkeys(unique, 0)
    numbers = dict.fromkeys(unique, False)

    def mine(lv: str, code: str) -> set[str]:
        n = counts.get(lv, 1)
        return {code} | {_with_index(code, k, n) for k in range(1, n + 1)}

    for _ in range(64):
        codes = {lv: _code(_words(lv), extra[lv], numbers[lv]) for lv in unique}
        owners: dict[str, set[str]] = {}
        for lv in unique:
            for c in mine(lv, codes[lv]):
                owners.setdefault(c, set()).add(lv)
        clash = {lv for who in owners.values() if len(who) > 1 for lv in who}
        if not clash:
            return codes
        grown = False
        for lv in unique:
            if lv not in clash:
                continue
            words = _words(lv)
            head = _kept(words, numbers[lv])[0]
            if not numbers[lv] and any(w.isdigit() for w in words):
                numbers[lv] = grown = True
            elif not head.isdigit() and len(head) > 1 + extra[lv]:
                extra[lv] += 1
                grown = True
        if not grown:
            break
    codes = {lv: _code(_words(lv), extra[lv], numbers[lv]) for lv in unique}
    taken: set[str] = set()
    for lv in unique:  # still clashing (identical letters): mark the repeats with X
        while mine(lv, codes[lv]) & taken:
            codes[lv] += "X"
        taken |= mine(lv, codes[lv])
    return codes


def piece_codes(pieces: list[Piece]) -> dict[str, PieceCode]:
    """Net piece name -> its PieceCode, for every piece of a net."""
    groups = split_groups(pieces)
    bases = [PATCH_NAME.match(g[0].name)["base"] if len(g) > 1 else g[0].name for g in groups]
    per_level: dict[str, list[str]] = {}
    for b in bases:
        per_level.setdefault(level_of(b), []).append(b)
    codes = level_codes([level_of(b) for b in bases], {lv: len(v) for lv, v in per_level.items()})
    out = {}
    for group, base in zip(groups, bases, strict=True):
        siblings = per_level[level_of(base)]
        code = _with_index(codes[level_of(base)], siblings.index(base) + 1, len(siblings))
        for k, p in enumerate(group):
            out[p.name] = PieceCode(p.name, base, level_of(base), code, k + 1 if len(group) > 1 else 0, len(group))
    return out
