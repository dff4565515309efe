"""Tokens passed as ?token= never reach the log."""

from __future__ import annotations

import logging

from websockets.sync.client import connect

from server.log_redaction import REDACTED, RedactTokens, redact_tokens


def test_redaction_replaces_only_token_values():
    line = '127.0.0.1:5 - "WebSocket /api/sorties/1/ws?x=1&token=spar_AbC-9_z&y=2" [accepted]'
    assert redact_tokens(line) == line.replace("spar_AbC-9_z", REDACTED)
    assert redact_tokens("/api/sorties?tokens=3&mytoken=4") == "/api/sorties?tokens=3&mytoken=4"


def test_the_filter_keeps_an_access_records_argument_shape():
    record = logging.LogRecord(
        "uvicorn.access", logging.INFO, __file__, 1, '%s - "%s %s HTTP/%s" %d',
        ("127.0.0.1:5", "GET", "/api/x?token=spar_secret", "1.1", 200), None,
    )  # fmt: skip
    assert RedactTokens().filter(record)
    assert record.args == ("127.0.0.1:5", "GET", f"/api/x?token={REDACTED}", "1.1", 200)


def test_a_websocket_opened_with_a_query_token_is_logged_without_it(server, tokens, caplog):
    with server.client(tokens.overseer) as c:
        sid = c.post("/api/sorties", json={"preset": "easy", "river_seed": 8}).json()["id"]
    try:
        # The embedded server logs at WARNING; its loggers are opened up for this test.
        with (
            caplog.at_level(logging.INFO, logger="uvicorn.error"),
            caplog.at_level(logging.INFO, logger="uvicorn.access"),
        ):
            with connect(f"{server.ws_url}/api/sorties/{sid}/ws?token={tokens.overseer}") as ws:
                ws.recv(timeout=5)
            with server.client() as c:
                c.get(f"/api/health?token={tokens.overseer}")
        logged = [r.getMessage() for r in caplog.records if r.name.startswith("uvicorn")]
        assert any(f"/api/sorties/{sid}/ws?token={REDACTED}" in m for m in logged), logged
        assert any(f"/api/health?token={REDACTED}" in m for m in logged), logged
        assert not any(tokens.overseer in m for m in logged)
    finally:
        with server.client(tokens.overseer) as c:
            c.post(f"/api/sorties/{sid}/stop")
