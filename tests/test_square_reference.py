"""A square map (``--res N``, ``RunParams(res=N)``) writes the same bytes it wrote before maps
could be W × H pixels: maps, images, figure, pyramid, JSON, tile files and the tile store's
manifest and key (so existing tile folders and caches are resumed and reused).

``tests/reference/square_outputs.json`` holds the SHA-256 of every file of a fixed set of small
runs, written by the code before non-square maps (``tests/reference/make_square_reference.py``):
mirrored and unmirrored, even and odd res, an off-centre window, flip, FTLE, trust and an atlas.
"""

import json
import os

import pytest

from reference.make_square_reference import CASES, api_digests, run_case

REF = json.loads(open(os.path.join(os.path.dirname(__file__), "reference", "square_outputs.json")).read())


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_square_run_writes_the_reference_bytes(case, tmp_path):
    got = run_case(case, tmp_path)
    want = REF[case[0]]
    assert sorted(got) == sorted(want)
    assert {k: v for k, v in got.items() if v != want[k]} == {}


def test_square_map_of_the_api_is_the_reference():
    assert api_digests() == REF["api_flip_15"]
