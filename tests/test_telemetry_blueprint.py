"""The default blueprint travels in the .rrd and every view it declares shows entities that exist."""

from __future__ import annotations

import re

import pytest
from rerun.chunk import RrdReader

from link.signing import SigningKey
from telemetry.recorder import Recorder
from telemetry.rrdread import read_recording
from telemetry.synthetic import make_traffic


@pytest.fixture(scope="module")
def rrd(tmp_path_factory):
    key = SigningKey.generate()
    path = tmp_path_factory.mktemp("bp") / "run.rrd"
    with Recorder(path, None, key=key) as rec:
        for k, p, t in make_traffic(0.3, key=key).payloads:
            rec.on_payload(k, p, t)
    return path


def _views(path) -> dict[str, dict]:
    """Blueprint views by id: class, name, origin, content queries, overrides (entity -> components)."""
    reader = RrdReader(path)
    (store,) = reader.blueprints()
    views: dict[str, dict] = {}
    for ch in reader.stream(store=store):
        m = re.match(r"^/view/([0-9a-f-]+)(/.*)?$", ch.entity_path)
        if not m:
            continue
        v = views.setdefault(m.group(1), {"overrides": {}})
        rb = ch.to_record_batch()
        row = {n: rb.column(n).to_pylist()[-1] for n in rb.schema.names
               if (rb.schema.field(n).metadata or {}).get(b"rerun:kind") == b"data"}
        if m.group(2) is None:
            v["class"] = row["ViewBlueprint:class_identifier"][0]
            v["name"] = row["ViewBlueprint:display_name"][0]
            v["origin"] = row["ViewBlueprint:space_origin"][0]
        elif m.group(2) == "/ViewContents":
            v["queries"] = row["ViewContents:query"]
        elif "/overrides/" in m.group(2):
            ent = m.group(2).split("/overrides/")[1].split("/visualizers")[0]
            v["overrides"].setdefault(ent, {}).update(row)
    return views


def _matches(query: str, origin: str, entity: str) -> bool:
    q = "/" + query.replace("$origin", origin).strip("/")
    rx = re.escape(q).replace(r"/\*\*", "(/.*)?").replace(r"\*", "[^/]+")
    return re.fullmatch(rx, entity) is not None


def test_views_are_the_promised_ones(rrd):
    views = {v["name"]: v for v in _views(rrd).values()}
    assert views["Hose and drogue (tanker axes)"]["class"] == "3D"
    assert views["Hose and drogue (tanker axes)"]["origin"].strip("/") == "world"
    dev = views["Drogue deviation (m): y + right, z + down"]
    assert dev["class"] == "TimeSeries" and dev["origin"].strip("/") == "plant/deviation_T"
    # y and z shown, x (along the hose) hidden
    assert dev["overrides"]["plant/deviation_T"]["SeriesLines:visible_series"] == [False, True, True]
    assert {"Fin angles (deg, unwrapped): commanded vs achieved", "Link latency (ms)", "Events", "Run"} <= set(views)
    assert any(name.startswith("Modes:") for name in views)


def test_every_view_shows_recorded_entities(rrd):
    r = read_recording(rrd)
    entities = set(r.entities) | set(r.static)
    for v in _views(rrd).values():
        origin = "/" + v["origin"].strip("/")
        shown = {e for e in entities for q in v["queries"] if _matches(q, origin, e)}
        assert shown, f"view {v['name']!r} ({v['queries']} at {origin}) matches nothing recorded"
        if v["name"].startswith("Fin angles"):
            assert shown == {"/fins/forward_deg", "/fins/aft_deg"}
        if v["name"].startswith("Modes:"):
            assert shown == {"/controller/watchdog_mode", "/controller/fin_mode", "/plant/failsafe"}
        if v["name"] == "Link latency (ms)":
            assert shown == {"/link/plant/latency_ms", "/link/controller/latency_ms"}
        if v["class"] == "3D":
            assert {"/world/hose", "/world/drogue", "/world/receiver", "/world/tanker"} <= shown
