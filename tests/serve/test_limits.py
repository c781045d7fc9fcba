"""The server's limits and safety: idle expiry, the test-run count, the token, loopback by
default, and ``lightloop serve`` refusing bad command lines on one line with exit 2."""

from __future__ import annotations

import time

import httpx
import pytest

from lightloop.bench.server import ServerProcess
from lightloop.cli import main


def serve_cli(capsys, *args):
    """``lightloop serve ARGS`` in this process (every case here fails before serving)."""
    rc = main(["serve", *args])
    out = capsys.readouterr()
    return rc, out.err


def test_idle_runs_expire_and_busy_ones_do_not():
    with ServerProcess(["toy:3x2", "--idle-timeout", "1.0"]) as srv, \
            httpx.Client(base_url=srv.url) as c:
        idle = c.post("/testcases/toy/select").json()["testid"]
        busy = c.post("/testcases/toy/select").json()["testid"]
        for _ in range(8):
            time.sleep(0.25)
            assert c.get(f"/kpi/{busy}").status_code == 200
        r = c.get(f"/kpi/{idle}")
        assert r.status_code == 410 and "expired after 1 s" in r.json()["message"]
        assert c.get(f"/kpi/{busy}").status_code == 200


def test_the_number_of_runs_is_bounded():
    with ServerProcess(["toy:3x2", "--max-tests", "2"]) as srv, httpx.Client(base_url=srv.url) as c:
        a = c.post("/testcases/toy/select").json()["testid"]
        c.post("/testcases/toy/select")
        r = c.post("/testcases/toy/select")
        assert r.status_code == 503
        assert "--max-tests 2" in r.json()["message"] and "/stop" in r.json()["message"]
        assert c.put(f"/stop/{a}").status_code == 200
        assert c.post("/testcases/toy/select").status_code == 200


def test_a_token_is_required_when_the_server_has_one(tmp_path):
    tok = tmp_path / "token"
    tok.write_text("s3cret-token-0123456789\n")
    with ServerProcess(["toy:3x2", "--token-file", str(tok)]) as srv, \
            httpx.Client(base_url=srv.url) as c:
        r = c.get("/version")
        assert r.status_code == 401 and "Authorization: Bearer" in r.json()["message"]
        assert r.headers["www-authenticate"] == "Bearer"
        assert c.get("/version", headers={"Authorization": "Bearer wrong"}).status_code == 401
        r = c.get("/version", headers={"Authorization": "Bearer s3cret-token-0123456789"})
        assert r.status_code == 200


@pytest.mark.parametrize("args, words", [
    (["toy:3x2", "--host", "0.0.0.0"], ["not a loopback address", "--token-file"]),
    ([], ["give a bundle"]),
    (["/no/such/bundle"], ["/no/such/bundle"]),
    (["toy:3x2", "--token-file", "/no/such/token"], ["--token-file", "cannot read"]),
    (["toy:3x2", "--max-tests", "0"], ["--max-tests"]),
    (["toy:3x2", "--port", "70000"], ["--port 70000"]),
])
def test_bad_command_lines_are_refused_on_one_line(capsys, args, words):
    rc, err = serve_cli(capsys, *args)
    assert rc == 2, err
    err = err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("lightloop serve: error:")
    for w in words:
        assert w in err, err


def test_a_short_token_is_refused(capsys, tmp_path):
    tok = tmp_path / "token"
    tok.write_text("short")
    rc, err = serve_cli(capsys, "toy:3x2", "--token-file", str(tok))
    assert rc == 2 and "at least 16 characters" in err


def test_two_scenarios_with_one_name_are_refused(capsys, tmp_path):
    for d in ("a", "b"):
        (tmp_path / d).mkdir()
        (tmp_path / d / "same.toml").write_text('bundle = "toy:3x2"\n')
    rc, err = serve_cli(capsys, "--scenario", str(tmp_path / "a" / "same.toml"),
                        "--scenario", str(tmp_path / "b" / "same.toml"))
    assert rc == 2 and "second test case named 'same'" in err


def test_a_test_case_too_big_for_the_memory_limit_is_refused_at_select():
    from lightloop.serve.errors import RequestError
    from lightloop.serve.registry import Limits, Registry
    from lightloop.serve.testcase import TestCase

    reg = Registry({"t": TestCase.from_bundle("toy:6x10")}, Limits(max_run_bytes=100_000))
    with pytest.raises(RequestError, match="--max-run-mib") as e:
        reg.select("t")
    assert e.value.status == 503 and not reg.runs
