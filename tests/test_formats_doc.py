"""docs/formats.md documents every unit, result key and log option the code knows."""
from __future__ import annotations

from pathlib import Path

import pytest

from aligner.cli.main import build_parser
from aligner.core import columns as C
from aligner.core.units import UNITS

DOC = (Path(__file__).resolve().parents[1] / "docs" / "formats.md").read_text(encoding="utf-8")


@pytest.mark.parametrize("quantity", sorted(UNITS))
def test_every_column_map_unit_is_documented(quantity):
    missing = [u for u in UNITS[quantity] if f"`{u}`" not in DOC]
    assert not missing, f"docs/formats.md does not name the {quantity} units {missing}"


def test_every_result_key_is_documented():
    keys = [v for k, v in vars(C).items() if k.startswith(("RESULT_", "OBSERVABLE_")) and isinstance(v, str)]
    missing = [k for k in keys if f"`{k}`" not in DOC]
    assert not missing, f"docs/formats.md does not name the result keys {missing}"


def test_every_estimate_option_is_documented():
    dests = vars(build_parser().parse_args(["estimate"]))
    wanted = ["--" + d.replace("_", "-") for d in dests if d not in ("func", "command")]
    missing = [o for o in wanted if f"`{o}" not in DOC]
    assert not missing, f"docs/formats.md does not mention {missing}"
