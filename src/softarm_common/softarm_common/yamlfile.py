"""YAML for files people write: a key given twice is an error, not the last one winning.

PyYAML keeps the last of two equal keys in a mapping, so a parameter added above an
old one of the same name (``max_pressure_kpa: 120.0`` over ``max_pressure_kpa: 250.0``)
or a second ``parameters:`` block would silently replace the first. ``load_yaml``
refuses it with the line of both; callers already turn ``yaml.YAMLError`` into an
error that names the file.
"""

from __future__ import annotations

from typing import Any

import yaml
from yaml.constructor import ConstructorError
from yaml.nodes import MappingNode

_MERGE_TAG = "tag:yaml.org,2002:merge"


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key repeated within one mapping."""

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, Any] = {}
        for key_node, _ in node.value:
            if key_node.tag == _MERGE_TAG:
                continue  # ``<<: *anchor``: merged keys may be overridden, as in safe_load
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.setdefault(key, key_node.start_mark)
            except TypeError:
                continue  # an unhashable key: SafeLoader says so itself
            if first is not key_node.start_mark:
                raise ConstructorError(
                    "while reading a mapping",
                    node.start_mark,
                    f"key {key!r} is given twice (first on line {first.line + 1}): "
                    "remove one, the first would be ignored",
                    key_node.start_mark,
                )
        return super().construct_mapping(node, deep=deep)


def load_yaml(text: str) -> Any:
    """Parse one YAML document as ``yaml.safe_load`` does, refusing repeated keys."""
    return yaml.load(text, Loader=_UniqueKeyLoader)
