"""The map kind is the one extension point: every registered kind provides every part, its
command-line arguments round-trip, and a kind's tile-store key holds its own options only
(an FTLE map resumes after a trust-only option changed; a trust map does not)."""

import argparse
import dataclasses
import json

import numpy as np
import pytest

from dpwarp.cli.flipmap import entry as flipmap_entry
from dpwarp.cli.map_args import add_map_arguments, options_from_args
from dpwarp.kinds import MAP_KINDS, ColorScale, KindOptions, MapKind, MapOptions, NoOptions, flag_of, spec_of, store_key
from dpwarp.params import ParamError, RunParams

KINDS = list(MAP_KINDS)
PARAMS = RunParams(res=4, t_max=2.0, dt=0.05)


def _ascii(text):
    return isinstance(text, str) and text.isascii()


@pytest.mark.parametrize("name", KINDS)
def test_every_kind_provides_every_part(name):
    mk = MAP_KINDS[name]
    assert mk.name == name and _ascii(mk.title) and mk.title and _ascii(mk.quantity) and mk.quantity
    own = mk.options()
    assert isinstance(own, KindOptions) and dataclasses.is_dataclass(own)
    with pytest.raises(dataclasses.FrozenInstanceError):
        own.x = 1
    for f in mk.option_fields():
        assert spec_of(f).help  # every option is an argument with its help
    factory = mk.job(own)
    assert callable(factory)
    assert _ascii(mk.units(PARAMS, own)) and mk.nan_means
    codes = [int(c) for c in mk.status_codes]
    assert codes and len(set(codes)) == len(codes)
    values = np.array([[0.5, 1.0], [np.nan, 1.5]])
    status = np.full((2, 2), codes[0], dtype=np.int32)
    for scale in (mk.fit(values[np.isfinite(values)], PARAMS, mk.colormap),
                  mk.fit_range(0.5, 1.5, PARAMS, mk.colormap), mk.fit_range(None, None, PARAMS, mk.colormap)):
        assert isinstance(scale, ColorScale) and scale.lo < scale.hi
        img = mk.image(values, status, scale, mk.missing_color)
        assert img.shape == (2, 2, 3) and img.dtype == np.uint8
    assert mk.scale_values(values[np.isfinite(values)]).ndim == 1
    if mk.categorical:
        entries = mk.legend(PARAMS, own)
        assert entries and all(code in codes and len(color) == 3 and _ascii(label) for code, color, label in entries)
    else:
        assert mk.legend is None and mk.colormap
    assert "log" in mk.renders
    json.dumps(mk.details(PARAMS, own))
    mk.check(PARAMS, own)  # the defaults fit the default run
    names = {f.name for f in mk.option_fields()}
    # the figure's words: (option name, text) pairs, and the key's title with a typeset unit
    assert all(key in names and isinstance(text, str) and text for key, text in mk.subtitle(PARAMS, own))
    head = mk.key_title(mk.units(PARAMS, own), own)
    assert head and "sqrt" not in head and "[]" not in head
    assert set(mk.explore_fields) <= names
    key = mk.store_key(PARAMS, MapOptions())
    assert key["map"] == name and set(key["options"]) <= names


def test_the_user_options_are_every_kinds_options():
    fields = {f.name: f for f in dataclasses.fields(MapOptions)}
    for mk in MAP_KINDS.values():
        for f in mk.option_fields():
            assert fields[f.name].default == f.default and spec_of(fields[f.name]) == spec_of(f)
    assert set(fields) == {f.name for mk in MAP_KINDS.values() for f in mk.option_fields()}
    with pytest.raises(TypeError):
        MapOptions(1e-9)  # keyword arguments only: the fields' order is the registry's
    # each kind checks its own: a bad value of any kind is refused, naming the option
    with pytest.raises(ParamError, match="--trust-tol"):
        MapOptions(trust_tol=0.0)
    with pytest.raises(ParamError, match="--delta0"):
        MapOptions(delta0=0.1, tol=0.01)
    assert MapOptions(renorm=np.int64(3)).renorm == 3 and type(MapOptions(tol=1).tol) is float


def _changed(f):
    """A valid value of option field ``f`` other than its default."""
    spec = spec_of(f)
    if spec.choices:
        return next(c for c in spec.choices if c != f.default)
    return f.default + 1 if spec.number == "int" else f.default * 2.0


@pytest.mark.parametrize("name", KINDS)
def test_kind_arguments_round_trip(name):
    mk = MAP_KINDS[name]
    p = argparse.ArgumentParser()
    add_map_arguments(p)
    # the defaults on the command line are the kind's own defaults
    assert mk.options_from_args(p.parse_args([])) == mk.options()
    want = {f.name: _changed(f) for f in mk.option_fields()}
    argv = ["--map", name] + [x for k, v in want.items() for x in (flag_of(k), str(v))]
    a = p.parse_args(argv)
    assert a.map == name
    assert mk.options_from_args(a) == mk.options(**want)
    assert mk.options_of(options_from_args(a)) == mk.options(**want)  # through the user-facing bundle


def test_a_kind_must_be_whole():
    def job(o):
        return None

    with pytest.raises(ValueError, match="legend"):
        MapKind("x", "x", "x", NoOptions, job, lambda p, o: "", "", "categorical", "", (0, 0, 0), (1,))
    with pytest.raises(ValueError, match="scale"):
        MapKind("x", "x", "x", NoOptions, job, lambda p, o: "", "", "bright", "viridis", (0, 0, 0), (1,))
    with pytest.raises(ValueError, match="KindOptions"):
        MapKind("x", "x", "x", dict, job, lambda p, o: "", "", "linear", "viridis", (0, 0, 0), (1,))
    # explore_by: an option with choices, the fields of every choice, each holding the option
    trust = MAP_KINDS["trust"]
    whole = dict(trust.explore_by[1])
    for bad in (("trust_tol", trust.explore_by[1]), ("trust_on", tuple(whole.items())[:-1]),
                ("trust_on", tuple({**whole, "flip": ("trust_ref",)}.items())),
                ("trust_on", tuple({**whole, "flip": ("trust_on", "tol")}.items()))):
        with pytest.raises(ValueError, match="explore_by"):
            dataclasses.replace(trust, explore_by=bad)
    # explore_choices_by: two options with choices, for every choice of the first some of the second's
    name, field, table = trust.explore_choices_by
    refs = dict(table)
    for bad in (("trust_tol", field, table), (name, "trust_tol", table), (name, field, table[:-1]),
                (name, field, tuple({**refs, "flip": ()}.items())),
                (name, field, tuple({**refs, "flip": ("halfdt", "dt/4")}.items()))):
        with pytest.raises(ValueError, match="explore_choices_by"):
            dataclasses.replace(trust, explore_choices_by=bad)


def test_store_keys_hold_the_kinds_own_options():
    base, trust_only, ftle_only = MapOptions(), MapOptions(trust_tol=0.5), MapOptions(renorm=3)
    assert store_key("ftle", PARAMS, base) == store_key("ftle", PARAMS, trust_only)
    assert store_key("ftle", PARAMS, base) != store_key("ftle", PARAMS, ftle_only)
    assert store_key("trust", PARAMS, base) != store_key("trust", PARAMS, trust_only)
    assert store_key("trust", PARAMS, base) == store_key("trust", PARAMS, ftle_only)
    # the tangent FTLE reads no twin; the twin FTLE does
    assert store_key("ftle", PARAMS, base) == store_key("ftle", PARAMS, MapOptions(delta0=1e-7))
    twin = MapOptions(ftle_method="twin")
    assert store_key("ftle", PARAMS, twin) != store_key("ftle", PARAMS, MapOptions(ftle_method="twin", delta0=1e-7))


SMALL = ["--res", "8", "--tile", "4", "--t-max", "2", "--dt", "0.05", "--device", "cpu"]


def _run(capsys, *args):
    code = flipmap_entry([*SMALL, *args])
    return code, capsys.readouterr().err


def test_ftle_tiles_resume_after_a_trust_option_changes_and_trust_tiles_do_not(tmp_path, capsys):
    ftle = str(tmp_path / "ftle")
    code, err = _run(capsys, "--map", "ftle", "--out", ftle)
    assert code == 0, err
    before = np.load(ftle + ".npy")
    code, err = _run(capsys, "--map", "ftle", "--trust-tol", "0.5", "--trust-on", "state", "--out", ftle)
    assert code == 0, err
    assert "holds every tile of this map: reusing them" in err and "0 of 2 tiles computed now" in err  # the top half: mirrored
    assert np.array_equal(np.load(ftle + ".npy"), before, equal_nan=True)
    # an FTLE option of its own does change its tiles
    code, err = _run(capsys, "--map", "ftle", "--renorm", "3", "--out", ftle)
    assert code == 2 and "other parameters" in err and len(err.strip().splitlines()) == 1, err

    trust = str(tmp_path / "trust")
    code, err = _run(capsys, "--map", "trust", "--out", trust)
    assert code == 0, err
    code, err = _run(capsys, "--map", "trust", "--renorm", "3", "--out", trust)  # an FTLE-only option
    assert code == 0 and "holds every tile of this map: reusing them" in err, err
    code, err = _run(capsys, "--map", "trust", "--trust-tol", "0.5", "--out", trust)
    assert code == 2 and "other parameters" in err and "trust_tol" in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1


def test_the_explorer_offers_each_kinds_fields():
    from dpwarp.explore import compute, view

    cat = compute.catalogue()["maps"]
    assert list(cat) == KINDS
    for name, mk in MAP_KINDS.items():
        assert cat[name]["fields"] == list(mk.explore_fields) and cat[name]["scale"] == mk.scale
        assert (cat[name]["fields_by"] is None) == (not mk.explore_by)
        assert (cat[name]["choices_by"] is None) == (not mk.explore_choices_by)
        assert set(mk.explore_fields) <= set(view.LAYER_KEYS)
        # (the twin's delta0 and tol pass whatever the map, unless the kind's own options leave it unread)
        unread = set(mk.explore_fields) - set(mk.explore_fields_of(None))
        query = {"map": name, **{k: v for k, v in (("delta0", "2e-9"), ("tol", "0.02")) if k not in unread}}
        layer = view.parse_layer(query, view.Limits())
        args = layer.flipmap_args()
        assert all(a.startswith("--") and "=" in a for a in args)  # one word each: --option=value
        flags = [a.split("=", 1)[0] for a in args]
        offered = [f for f in flags if f.replace("-", "_")[2:] in view.OPTION_FIELDS]
        assert offered == [flag_of(f) for f in mk.explore_fields_of(layer.options)]
        assert ("--colormap" in flags) != mk.categorical
    with pytest.raises(ParamError, match="tol"):
        view.parse_layer({"map": "horizon", "tol": "4"}, view.Limits())
    with pytest.raises(ParamError, match="delta0"):
        view.parse_layer({"map": "horizon", "delta0": "x"}, view.Limits())


def test_the_trust_figure_names_the_reference_the_run_had():
    """dt/2 for fixed steps; for an adaptive pair the reference is the same pair at rtol/10."""
    from dpwarp.kinds.trust import TrustOptions

    mk = MAP_KINDS["trust"]
    fixed = dict(mk.subtitle(PARAMS, TrustOptions()))
    adaptive = dict(mk.subtitle(PARAMS.replace(integrator="dopri54"), TrustOptions()))
    assert fixed["trust_ref"] == "reference: half the step" and adaptive["trust_ref"] == "reference: rtol/10"
    assert dict(mk.subtitle(PARAMS.replace(integrator="dopri54"), TrustOptions(trust_ref="fp64")))["trust_ref"] == \
        "reference: float64"
