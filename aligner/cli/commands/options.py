"""What the subcommands share: parsing --set NAME=VALUE and refusing options that do
not apply."""
from __future__ import annotations

import json

from ...core.errors import refuse  # noqa: F401  (the subcommands' refusals: aligner.core.errors holds it)


def parse_set(items, *, comma_lists: bool = False) -> dict:
    """{name: value} from NAME=VALUE strings. VALUE is JSON (numbers, true/false, null,
    lists); with comma_lists, else comma-separated numbers (one number alone is a
    number); else the plain string (e.g. solve=rootfinder)."""
    out = {}
    for item in items:
        name, eq, text = item.partition("=")
        if not eq or not name.strip():
            raise ValueError(f"--set expects NAME=VALUE, got {item!r}")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
            if comma_lists:
                try:
                    nums = [float(x) for x in text.split(",")]
                except ValueError:
                    pass
                else:
                    value = nums[0] if len(nums) == 1 else nums
        out[name.strip()] = value
    return out
