"""Reading a small YAML file that may be hostile.

`yaml.safe_load` builds no Python objects beyond plain data, but it still expands
aliases (a "billion laughs" document of a few hundred bytes becomes gigabytes) and
recurses once per nesting level. So before loading, the file is size-limited and its
event stream is checked: no anchors or aliases, bounded nesting, no duplicate keys
(which safe_load would silently resolve to the last one), bounded node count.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

MAX_FILE_BYTES = 1 << 20
MAX_DEPTH = 16
# A calibration file has about 60 nodes; the limit keeps a large hostile file from
# costing seconds of parsing on a board.
MAX_NODES = 10_000


class YamlFileError(ValueError):
    """The file cannot be read as a plain YAML document; str is one line without the path."""


def load_yaml_file(path: str | os.PathLike[str], max_bytes: int = MAX_FILE_BYTES, max_depth: int = MAX_DEPTH) -> Any:
    """The plain data of one YAML document (None for an empty file)."""
    path = Path(path)
    try:
        if not path.is_file():
            raise YamlFileError("not found or not a regular file; pass the path of a YAML file")
        size = path.stat().st_size
        if size > max_bytes:
            raise YamlFileError(f"file is {size} bytes, larger than the {max_bytes}-byte limit for a YAML file")
        with open(path, "rb") as stream:
            raw = stream.read(max_bytes + 1)
    except OSError as error:
        raise YamlFileError(f"cannot be read ({error.strerror or error})") from None
    if len(raw) > max_bytes:
        raise YamlFileError(f"file is larger than the {max_bytes}-byte limit for a YAML file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as error:
        raise YamlFileError(f"is not UTF-8 text (byte {error.start}); expected a YAML file") from None
    return load_yaml_text(text, max_bytes, max_depth)


def load_yaml_text(text: str, max_bytes: int = MAX_FILE_BYTES, max_depth: int = MAX_DEPTH) -> Any:
    """The plain data of one YAML document held as text, with the limits of load_yaml_file."""
    size = len(text.encode("utf-8", "surrogatepass"))
    if size > max_bytes:
        raise YamlFileError(f"file is {size} bytes, larger than the {max_bytes}-byte limit for a YAML file")
    try:
        check_events(text, max_depth)
        return yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise YamlFileError(f"is not valid YAML ({_one_line(error)})") from None
    except ValueError as error:  # e.g. an integer of more digits than Python converts (4300)
        raise YamlFileError(f"holds a value that cannot be read ({_one_line(error).split(';')[0]})") from None


def check_events(text: str, max_depth: int = MAX_DEPTH, max_nodes: int = MAX_NODES) -> None:
    """Refuse anchors, aliases, deep nesting, too many nodes, duplicate keys and several documents."""
    # One frame per open collection: [is_mapping, next node is a key, keys seen].
    open_collections: list[list[Any]] = []
    documents = nodes = 0
    for event in yaml.parse(text, Loader=yaml.SafeLoader):
        if isinstance(event, yaml.DocumentStartEvent):
            documents += 1
            if documents > 1:
                raise YamlFileError(f"holds several YAML documents (line {_line(event)}); expected one")
        if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None) is not None:
            raise YamlFileError(f"uses a YAML anchor or alias (line {_line(event)}); write the values out in full")
        if isinstance(event, (yaml.ScalarEvent, yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            nodes += 1
            if nodes > max_nodes:
                raise YamlFileError(f"holds more than {max_nodes} values (line {_line(event)}); not a calibration file")
            if open_collections and open_collections[-1][0]:
                parent = open_collections[-1]
                if parent[1] and isinstance(event, yaml.ScalarEvent):
                    if event.value in parent[2]:
                        raise YamlFileError(f"repeats the key {event.value!r} (line {_line(event)}); keep one")
                    parent[2].add(event.value)
                parent[1] = not parent[1]
            if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                open_collections.append([isinstance(event, yaml.MappingStartEvent), True, set()])
                if len(open_collections) > max_depth:
                    raise YamlFileError(
                        f"is nested more than {max_depth} levels deep (line {_line(event)}); "
                        "a calibration file needs at most 4"
                    )
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            open_collections.pop()


def _line(event: yaml.Event) -> int:
    return event.start_mark.line + 1 if event.start_mark is not None else 0


def _one_line(error: Exception) -> str:
    problem = getattr(error, "problem", None)
    mark = getattr(error, "problem_mark", None)
    if problem and mark is not None:
        return f"{problem} at line {mark.line + 1}, column {mark.column + 1}"
    return " ".join(str(error).split())
