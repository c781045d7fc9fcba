"""``lightloop serve``: the room as an HTTP test bench for anyone's controller.

``lightloop serve BUNDLE [--scenario S.toml ...] [--host 127.0.0.1] [--port 5000]
[--token-file F]`` serves one test case per scenario (named after the file; without
``--scenario``, one named after the room with ``simulate``'s defaults). ``BUNDLE`` (a
bundle directory or ``toy:NXxNY``) replaces the scenarios' own bundles; without it each
scenario uses the bundle it names. The server listens on loopback unless ``--host`` says
otherwise, and any other address needs ``--token-file`` (clients then send ``Authorization:
Bearer <token>``). ``--port 0`` picks a free port. The first line on stdout is ``lightloop
serve: listening on http://HOST:PORT`` (tools read the port there). See docs/serve.md.
"""

from __future__ import annotations

import ipaddress
import socket
import sys
from pathlib import Path

from ..bundle.errors import UserError
from .registry import Limits
from .testcase import TestCase


class ServeError(UserError):
    """A bad ``lightloop serve`` command line."""


def add_commands(subparsers) -> None:
    p = subparsers.add_parser(
        "serve", help="serve a room as a BOPTEST-style HTTP test bench for any controller",
        description="Serve a bundle's room (and scenarios) as an HTTP test bench with BOPTEST's "
                    "routes: clients select a test case, advance with fixture commands and read "
                    "sensor readings and KPIs (docs/serve.md).")
    p.add_argument("bundle", nargs="?", help="bundle directory or toy:NXxNY (replaces the "
                                             "scenarios' bundles; optional with --scenario)")
    add_server_args(p)
    p.set_defaults(func=_serve)


def add_server_args(p) -> None:
    p.add_argument("--scenario", action="append", default=[], metavar="S.toml",
                   help="a scenario file; one test case each (repeatable)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default loopback; "
                                                       "any other needs --token-file)")
    p.add_argument("--port", type=int, default=5000, help="port (default 5000; 0: a free one)")
    p.add_argument("--token-file", metavar="F", help="file holding the bearer token clients send")
    p.add_argument("--max-tests", type=int, default=Limits.max_tests,
                   help=f"test runs held at once (default {Limits.max_tests})")
    p.add_argument("--idle-timeout", type=float, default=Limits.idle_timeout_s, metavar="S",
                   help=f"drop a run after S seconds without a request (default {Limits.idle_timeout_s:g})")
    p.add_argument("--max-run-mib", type=float, default=Limits.max_run_bytes / 2 ** 20, metavar="MIB",
                   help="results memory per test run (default %(default)g MiB)")


def load_cases(bundle: str | None, scenarios: list[str]) -> dict[str, TestCase]:
    """The test cases of a command line (see module docstring)."""
    if not bundle and not scenarios:
        raise ServeError("give a bundle (a directory or toy:NXxNY) or at least one --scenario")
    if not scenarios:
        cases = [TestCase.from_bundle(bundle)]
    else:
        cases = [TestCase.from_scenario(s, bundle=bundle) for s in scenarios]
    out: dict[str, TestCase] = {}
    for c, src in zip(cases, scenarios or [bundle]):
        if c.name in out:
            raise ServeError(f"--scenario {src}: a second test case named {c.name!r} (test cases "
                             "are named after their files); rename one file")
        out[c.name] = c
    return out


def read_token(path: str | None) -> str | None:
    if path is None:
        return None
    p = Path(path)
    try:
        token = p.read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError) as e:
        raise ServeError(f"--token-file {p}: cannot read it ({e}); give a file holding the token")
    if len(token) < 16 or any(c.isspace() for c in token):
        raise ServeError(f"--token-file {p}: the token must be one word of at least 16 characters "
                         "(e.g. python -c 'import secrets; print(secrets.token_urlsafe(32))' > F)")
    return token


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def limits_of(args) -> Limits:
    if args.max_tests < 1 or not args.idle_timeout > 0 or not args.max_run_mib > 0:
        raise ServeError("--max-tests must be >= 1, --idle-timeout and --max-run-mib > 0")
    return Limits(max_tests=args.max_tests, idle_timeout_s=args.idle_timeout,
                  max_run_bytes=int(args.max_run_mib * 2 ** 20))


def bind(host: str, port: int) -> socket.socket:
    if not 0 <= port <= 65535:
        raise ServeError(f"--port {port}: give 0..65535 (0: a free port)")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        raise ServeError(f"--host {host}: cannot resolve it ({e}); give an address such as 127.0.0.1")
    fam, _, _, _, addr = infos[0]
    sock = socket.socket(fam, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    # accepted connections inherit it: without it a kept-alive client waits ~40 ms per
    # answer (Nagle's algorithm against the client's delayed ACK)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    try:
        sock.bind(addr)
    except OSError as e:
        sock.close()
        raise ServeError(f"--host {host} --port {port}: cannot listen there ({e.strerror}); "
                         "pick another port (0: a free one)")
    sock.listen(128)
    return sock


def _serve(args) -> int:
    import uvicorn

    from ..bundle.lifetime import exit_with_parent
    from .app import create_app

    exit_with_parent()  # started by lightloop bench (it names itself): die with it

    token = read_token(args.token_file)
    if not is_loopback(args.host) and token is None:
        raise ServeError(f"--host {args.host} is not a loopback address: anyone who can reach it "
                         "could drive the bench; give --token-file F (a secret clients send as "
                         "'Authorization: Bearer <token>'), or serve on 127.0.0.1")
    limits = limits_of(args)
    cases = load_cases(args.bundle, args.scenario)
    sock = bind(args.host, args.port)
    host, port = sock.getsockname()[:2]
    shown = f"[{host}]" if ":" in host else host
    print(f"lightloop serve: listening on http://{shown}:{port} (test cases: {', '.join(cases)}; "
          "API docs at /docs; Ctrl-C stops)", flush=True)
    app = create_app(cases, token=token, limits=limits)
    # BLAS runs on one thread (lightloop.cli.blas_threads wraps every command): the server's
    # products are 3M x 3N mat-vecs, and waking a second thread costs milliseconds.
    config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="on")
    server = uvicorn.Server(config)
    try:
        server.run(sockets=[sock])
    finally:
        sock.close()
    print("lightloop serve: stopped", file=sys.stderr)
    return 0
