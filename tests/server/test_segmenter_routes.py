"""The OpenCV segmenter's parameters from the admin API: read, change (validated, with
the reason when refused), persisted across restarts, reset; sorties store theirs."""

from __future__ import annotations

import json
import logging

import pytest

from core.perception.water_segmenter import SegmenterParamsError, WaterSegmenterParams
from server.segmenter_settings import FIELDS, SegmenterSettings


def get(server, token):
    with server.client(token) as c:
        return c.get("/api/segmenter")


def put(server, token, body):
    with server.client(token) as c:
        return c.put("/api/segmenter", json=body)


def test_read_change_and_reset_the_parameters(server, tokens):
    first = get(server, tokens.admin)
    assert first.status_code == 200
    out = first.json()
    assert out["name"] == "opencv-water" and out["source"] == "environment"
    assert out["params"] == WaterSegmenterParams().as_dict() == out["defaults"]
    assert set(out["fields"]) == set(out["params"])
    assert out["fields"]["hue_min"] == {
        "min": 0,
        "max": 179,
        "integer": True,
        "help": FIELDS["hue_min"]["help"],
    }

    r = put(server, tokens.admin, {"hue_min": 80, "texture_max": 35.5})
    assert r.status_code == 200, r.text
    assert r.json()["source"] == "admin"
    assert r.json()["params"]["hue_min"] == 80 and r.json()["params"]["texture_max"] == 35.5
    assert r.json()["params"]["hue_max"] == 106  # untouched fields keep their values
    saved = json.loads((server.settings.data_dir / "segmenter.json").read_text())
    assert saved["hue_min"] == 80
    with server.client(tokens.admin) as c:
        audit = c.get("/api/audit", params={"limit": 20}).json()
    change = next(a for a in audit if a["action"] == "segmenter.update")
    assert change["detail"]["hue_min"] == {"from": 86, "to": 80}

    with server.client(tokens.admin) as c:
        reset = c.post("/api/segmenter/reset")
    assert reset.status_code == 200 and reset.json()["source"] == "environment"
    assert reset.json()["params"] == WaterSegmenterParams().as_dict()
    assert not (server.settings.data_dir / "segmenter.json").exists()


@pytest.mark.parametrize(
    ("body", "reason"),
    [
        ({"hue_min": 500}, "hue_min must be within [0, 179], got 500"),
        ({"hue_max": 50}, "hue_max must be within [86, 179], got 50"),  # below hue_min
        ({"value_min": -1}, "value_min must be within [0, 255], got -1"),
        ({"texture_window": 4}, "texture_window must be odd, got 4"),
        ({"close_size": 40}, "close_size must be within [0, 31], got 40"),
        # Past 64 bits (found by tests/server/test_api_fuzz.py: a 500 before).
        ({"saturation_min": 2**64}, f"saturation_min must be within [0, 255], got {2**64}"),
        ({}, "no parameter given"),
    ],
)
def test_out_of_range_values_are_refused_with_the_reason(server, tokens, body, reason):
    before = get(server, tokens.admin).json()["params"]
    r = put(server, tokens.admin, body)
    assert r.status_code == 422 and r.json()["detail"] == reason
    assert get(server, tokens.admin).json()["params"] == before  # nothing changed


@pytest.mark.parametrize(
    "body",
    [{"hue_min": "90"}, {"hue_min": 90.5}, {"saturation": 10}, {"close_size": True}],
)
def test_wrong_types_and_unknown_fields_are_refused(server, tokens, body):
    r = put(server, tokens.admin, body)
    assert r.status_code == 422
    assert get(server, tokens.admin).json()["params"] == WaterSegmenterParams().as_dict()


def test_only_an_admin_tunes_the_segmenter(server, tokens):
    assert get(server, tokens.overseer).status_code == 403
    assert put(server, tokens.overseer, {"hue_min": 80}).status_code == 403


def test_a_simulated_sortie_stores_its_ground_truth_segmenter(server, tokens):
    with server.client(tokens.overseer) as c:
        r = c.post("/api/sorties", json={"preset": "easy", "river_seed": 1, "ic_seed": 1})
        assert r.status_code == 201, r.text
        assert r.json()["segmenter"] == {"name": "ground-truth", "params": None}
        c.post(f"/api/sorties/{r.json()['id']}/stop")


def test_the_form_ranges_are_the_ones_the_segmenter_checks():
    # Each bound is accepted and one past it refused (with the dependants made room for).
    room = {
        "hue_min": {"hue_max": 179},
        "hue_max": {"hue_min": 0},
        "value_min": {"value_max": 255},
        "value_max": {"value_min": 0},
    }
    for name, info in FIELDS.items():
        for value in (info["min"], info["max"]):  # (texture_window's are 0 and 31: valid)
            params = WaterSegmenterParams(**{name: value, **room.get(name, {})})
            assert getattr(params, name) == value
        for bad in (info["min"] - 1, info["max"] + 1):
            with pytest.raises(SegmenterParamsError):
                WaterSegmenterParams(**{name: bad, **room.get(name, {})})


def test_changes_survive_a_restart_and_a_damaged_file_falls_back(tmp_path, caplog):
    env = {"hue_min": 84}
    settings = SegmenterSettings(tmp_path, env)
    assert settings.get().hue_min == 84 and settings.source == "environment"
    settings.update({"saturation_min": 70})
    again = SegmenterSettings(tmp_path, env)
    assert again.get().saturation_min == 70 and again.get().hue_min == 84
    assert again.source == "admin"
    (tmp_path / "segmenter.json").write_text("{not json")
    with caplog.at_level(logging.ERROR):
        damaged = SegmenterSettings(tmp_path, env)
    assert damaged.get() == WaterSegmenterParams(hue_min=84)
    assert "segmenter.json" in caplog.text
    with pytest.raises(SegmenterParamsError, match="unknown segmenter parameter"):
        SegmenterSettings(tmp_path, {"hue": 3})


def test_bad_environment_values_stop_spar_serve_with_the_reason(tmp_path):
    import typer
    from typer.testing import CliRunner

    from server.cli.serve_command import serve_command

    app = typer.Typer()
    app.command()(serve_command)
    result = CliRunner().invoke(
        app,
        ["--data-dir", str(tmp_path), "--port", "18290", "--no-map"],
        env={"SPAR_SEGMENTER_PARAMS": json.dumps({"hue_min": 400})},
    )
    assert result.exit_code == 2
    assert "hue_min must be within [0, 179], got 400" in result.output
