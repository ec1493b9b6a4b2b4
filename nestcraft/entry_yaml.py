"""Reading a catalog entry file safely: size-limited before it is read, UTF-8, YAML without repeated keys,
bounded nesting and alias expansion, every mistake one CatalogError line naming the file.

libyaml (CSafeLoader) parses; plain PyYAML keeps the last of two equal keys silently and recurses without
bound, and a few kB of aliases can expand to billions of values in the schema's validation.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from nestcraft.errors import CatalogError

MAX_ENTRY_BYTES = 1_000_000  # an entry file is read only below this size: a model takes a few kB
MAX_DEPTH = 32  # nesting of mappings and lists; the deepest legitimate one (`inside` selections) is ~10
MAX_NODES = 200_000  # scalars, mappings and lists after aliases are expanded (a YAML "billion laughs")
SHOWN = 60  # characters of a bad value quoted in an error message


def read_entry_yaml(path: Path):
    """The YAML document of an entry file (any type; the caller checks it is a mapping)."""
    source = str(path)
    if not path.exists():
        raise CatalogError("catalog entry not found", source)
    if not path.is_file():
        raise CatalogError("is a folder, not a catalog entry file (.yaml)", source)
    size = path.stat().st_size
    if size > MAX_ENTRY_BYTES:
        raise CatalogError(f"entry file is {size:,} bytes; at most {MAX_ENTRY_BYTES:,} (an entry takes a few kB)",
                           source)
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CatalogError(f"not UTF-8 text: byte 0x{raw[exc.start]:02x} at offset {exc.start}", source) from None
    return _parse(text, source)


class _EntryLoader(yaml.CSafeLoader if hasattr(yaml, "CSafeLoader") else yaml.SafeLoader):
    """Safe YAML that refuses a key given twice in one mapping (plain YAML keeps the last silently)."""

    def construct_mapping(self, node, deep=False):
        seen: dict = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.get(key)
            except TypeError:  # an unhashable key (a list or mapping): the constructor explains it
                break
            if first is not None:
                raise ValueError(f"duplicate key {shown(key)} on line {key_node.start_mark.line + 1} "
                                 f"(first on line {first})")
            seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)


def _check_shape(root: yaml.Node) -> None:
    """Refuse a document nested deeper than MAX_DEPTH or larger than MAX_NODES once aliases are expanded,
    walking the composed nodes iteratively (no recursion, no construction yet)."""
    stack, count = [(root, 1)], 0
    while stack:
        node, depth = stack.pop()
        count += 1
        if depth > MAX_DEPTH:
            raise ValueError(f"nested deeper than {MAX_DEPTH} levels (line {node.start_mark.line + 1})")
        if count > MAX_NODES:
            raise ValueError(f"more than {MAX_NODES} values once aliases are expanded")
        if isinstance(node, yaml.SequenceNode):
            stack.extend((child, depth + 1) for child in node.value)
        elif isinstance(node, yaml.MappingNode):
            stack.extend((part, depth + 1) for pair in node.value for part in pair)


def _parse(text: str, source: str):
    """The YAML document of an entry, or CatalogError with its first line of explanation."""
    loader = _EntryLoader(text)
    try:
        root = loader.get_single_node()
        if root is None:
            return None
        _check_shape(root)
        return loader.construct_document(root)
    except yaml.YAMLError as exc:
        raise CatalogError(f"not valid YAML: {_first_line(exc)}", source) from None
    except ValueError as exc:
        raise CatalogError(f"not valid YAML: {exc}", source) from None
    except RecursionError:  # a composer nested beyond Python's stack (only before _check_shape could run)
        raise CatalogError(f"not valid YAML: nested deeper than {MAX_DEPTH} levels", source) from None
    finally:
        loader.dispose()


def _first_line(exc: yaml.YAMLError) -> str:
    problem = getattr(exc, "problem", None)
    mark = getattr(exc, "problem_mark", None)
    if problem and mark is not None:
        return shown(f"{problem} (line {mark.line + 1}, column {mark.column + 1})", 200, quote=False)
    return shown(str(exc).splitlines()[0], 200, quote=False)


def shown(value, limit: int = SHOWN, quote: bool = True) -> str:
    """A value for an error message: its repr (or text), cut to `limit` characters."""
    text = repr(value) if quote else str(value)
    return text if len(text) <= limit else f"{text[:limit - 12]}... ({len(text)} chars)"
