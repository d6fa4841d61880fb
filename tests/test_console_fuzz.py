"""Fuzz: malformed and hostile WebSocket messages at a console on the simulated rig.

Every text message gets a reply (an error for anything not valid), the console stays up,
and the rig never moves: the simulator's exchanged-sample counter, the rig state and the
legs the console reports stay as they were, and nothing is written into the runs folder.
As the rig server's fuzz test does, messages come from a page holding control (so they
pass the control gate and reach the argument checks) and from a view-only page.
"""

from __future__ import annotations

import contextlib
import json

import numpy as np
import pytest
from test_workflow import short_target

from shakerlab.console.browser import ConsoleThread
from shakerlab.console.protocol import MAX_MESSAGE_BYTES, OPERATIONS, ConsoleProtocolError, decode

N_MESSAGES = 1500
HOSTILE_NAMES = ["../../etc/passwd", "/etc/passwd", "targets/../../../x", "targets/short.h5/..", "a\x00b",
                 "bundled:XX", "bundled:", "", "x" * 300, "~root/.ssh/id_rsa", "C:\\Windows\\x", "%2e%2e/x",
                 "targets/./short.h5", "targets//short.h5", " targets/short.h5", "runs", "targets",
                 "targets/short.h5\n", "targets/short.h5;rm -rf /", "<script>alert(1)</script>"]


def _value(rng: np.random.Generator, depth: int = 0):
    k = int(rng.integers(11 if depth < 3 else 7))
    if k == 0:
        return int(rng.integers(-2**62, 2**62))
    if k == 1:
        return float(rng.choice([0.0, -1.0, 1e-320, 1e308, -1e308, 0.05, 1.0, 2.0, 399.9, 401.0]))
    if k == 2:
        return "".join(chr(int(c)) for c in rng.integers(1, 0x2FF, int(rng.integers(0, 30))))
    if k == 3:
        return bool(rng.integers(2))
    if k == 4:
        return None
    if k == 5:
        return str(rng.choice(HOSTILE_NAMES))
    if k == 6:
        return int(rng.choice([0, 1, 255, 256, 65537, 2**31, -1, 50, 51, 17]))
    if k in (7, 8):
        return [_value(rng, depth + 1) for _ in range(int(rng.integers(0, 4)))]
    return {str(_value(rng, depth + 1)): _value(rng, depth + 1) for _ in range(int(rng.integers(0, 3)))}


def _invalid_job(rng: np.random.Generator, op: str, i: int) -> dict:
    """A job request that must be refused: a hostile name, or the real target with a bad option."""
    spec = OPERATIONS[op]
    name_arg = next(n for n, a in spec.args.items() if a.required)
    args = {name_arg: str(rng.choice(HOSTILE_NAMES))}
    if op in ("replicate", "identify") and rng.random() < 0.5:
        args[name_arg] = "targets/short.h5"            # exists: an option must be what refuses it
        bad = {"band": [[20.0, 2.0], [0.0, 10.0], [1.0, 1e9], "2 20", [1, None]],
               "period": [0, 255, 10**9, 1.5, "1024"], "realisations": [0, 17, -3, True],
               "steps": [0, 5, None], "seed": [-1, 2**40, 0.5]}
        if op == "replicate":
            bad.update({"tolerance": [0.0, -0.05, 2.0, "0.05", True], "max_iterations": [0, 51, 10**9, 2.5]})
        key = str(rng.choice(sorted(bad)))
        args[key] = bad[key][int(rng.integers(len(bad[key])))]
    return {"op": op, "id": i, "args": args}


def _message(rng: np.random.Generator, i: int):
    """One malformed or hostile message (text, or bytes for a binary frame)."""
    kind = int(rng.integers(12))
    ops = list(OPERATIONS)
    if kind == 0:
        return rng.bytes(int(rng.integers(0, 200)))
    if kind == 1:
        raw = bytearray(json.dumps({"op": str(rng.choice(ops)), "id": i, "args": {}}).encode())
        for j in rng.integers(0, len(raw), 3):
            raw[j] = int(rng.integers(32, 127))
        text = raw.decode("ascii", "replace")
        try:
            decode(text)
        except ConsoleProtocolError:
            return text
        return "{" + text                       # still valid after the flips: break it
    if kind == 2:
        return json.dumps(_value(rng))
    if kind == 3:
        return "[" * int(rng.integers(1000, 5000))
    if kind == 4:
        return json.dumps({"op": "ping", "id": i, "pad": "x" * int(rng.integers(10, 100))})
    if kind == 5:
        return '{"op": "replicate", "id": 1, "args": {"target": "targets/short.h5", "tolerance": NaN}}'
    if kind == 6:
        return json.dumps({"op": _value(rng), "id": i, "args": {}})
    if kind == 7:   # estop aside: a valid one latches the e-stop (which any page may do)
        op = str(rng.choice([o for o in ops if o != "estop"]))
        return json.dumps({"op": op, "id": _value(rng), "args": _value(rng)})
    if kind == 8:
        return json.dumps({"op": "x" * int(rng.integers(41, 500)), "id": i})
    if kind == 9:
        op = str(rng.choice(["abort", "reset", "estop", "ping", "runs", "control"]))
        return json.dumps({"op": op, "id": i, "args": {str(_value(rng)): _value(rng)}})
    return json.dumps(_invalid_job(rng, str(rng.choice(["replicate", "identify", "iterate", "play"])), i))


def test_decode_refuses_each_malformed_message_naming_the_problem():
    cases = [
        ("", "not JSON"), ("[]", "JSON object"), ('{"op": 1}', "'op'"), ('{"op": "dance"}', "unknown op"),
        ('{"op": "ping", "x": 1}', "unknown message keys"), ('{"op": "ping", "args": []}', "'args' must be"),
        ('{"op": "ping", "id": true}', "'id'"), ('{"op": "ping", "id": 9007199254740993}', "'id'"),
        ('{"op": "replicate", "args": {}}', "missing argument 'target'"),
        ('{"op": "replicate", "args": {"target": "t", "tolerance": "0.05"}}', "must be a number"),
        ('{"op": "replicate", "args": {"target": "t", "tolerance": NaN}}', "not JSON"),
        ('{"op": "replicate", "args": {"target": "t", "band": [20, 2]}}', "0 < low < high"),
        ('{"op": "replicate", "args": {"target": "t", "max_iterations": 0}}', "below the minimum"),
        ('{"op": "replicate", "args": {"target": "t", "period": 1e9}}', "integer"),
        ('{"op": "control", "args": {"take": 1}}', "true or false"),
        ('{"op": "play", "args": {"drive": "d", "speed": 2}}', "unknown argument"),
        ("[" * 20000, f"larger than {MAX_MESSAGE_BYTES}"), ("[" * 10000, "nested too deeply"),
    ]
    for raw, fragment in cases:
        with pytest.raises(ConsoleProtocolError, match=None) as err:
            decode(raw)
        assert fragment in str(err.value), (raw[:60], str(err.value))
    with pytest.raises(ConsoleProtocolError, match="binary"):
        decode(b'{"op": "ping"}')
    assert decode('{"op": "replicate", "id": 3, "args": {"target": "t", "band": [2, 20]}}').args == \
        {"target": "t", "band": [2.0, 20.0]}


@pytest.fixture(scope="module")
def console(tmp_path_factory):
    """A console on the simulated rig, served from a thread of this process, with a 6 s target."""
    from shakerlab import rig as rigmod

    folder = tmp_path_factory.mktemp("console-fuzz")
    (folder / "runs" / "targets").mkdir(parents=True)
    short_target(folder / "runs" / "targets" / "short.h5", seconds=6.0)
    with ConsoleThread(rigmod.load(), folder / "runs") as c:
        yield c


def _connect(stack: contextlib.ExitStack, url: str, name: str) -> tuple[object, dict]:
    """A page's WebSocket (closed with ``stack``) and its welcome message."""
    from websockets.sync.client import connect

    ws = stack.enter_context(connect(url.replace("http://", "ws://") + f"ws?name={name}",
                                     origin=url.rstrip("/"), open_timeout=10, max_size=2**24))
    welcome = json.loads(ws.recv(10))
    assert welcome["type"] == "welcome"
    return ws, welcome


def _reply(ws, timeout: float = 10.0) -> tuple[dict, dict | None]:
    """The next reply and the last telemetry message received before it."""
    last = None
    while True:
        m = json.loads(ws.recv(timeout))
        if m["type"] == "telemetry":
            last = m
        elif m["type"] == "reply":
            return m, last


def _telemetry(ws) -> dict:
    while True:
        m = json.loads(ws.recv(10))
        if m["type"] == "telemetry":
            return m


def test_hostile_websocket_messages_get_error_replies_and_never_move_the_rig(console):
    with contextlib.ExitStack() as stack:
        _hostile_session(stack, console)


def _hostile_session(stack: contextlib.ExitStack, console) -> None:
    from websockets.exceptions import ConnectionClosed

    rng = np.random.default_rng(14)
    controller, welcome = _connect(stack, console.url, "controller")
    viewer, _ = _connect(stack, console.url, "viewer")
    controller.send(json.dumps({"op": "control", "id": 0, "args": {"take": True}}))
    assert _reply(controller)[0]["ok"]
    before = _telemetry(viewer)
    assert before["state"] == "disarmed"
    samples0 = before["health"]["samples"]
    errors = 0
    for i in range(N_MESSAGES):
        ws = controller if i % 3 else viewer
        msg = _message(rng, i)
        if isinstance(msg, str) and msg.lstrip().startswith('{"op": "control"'):
            msg = msg.replace('"take"', '"tak"')      # the controller keeps control; the viewer gets none
        ws.send(msg)
        reply, telem = _reply(ws)
        parsed = None
        try:
            parsed = decode(msg) if isinstance(msg, str) else None
        except ConsoleProtocolError:
            pass
        if parsed is None or parsed.op in ("replicate", "identify", "iterate", "play", "control"):
            assert not reply["ok"], (msg[:200], reply)
            assert reply["error"]["type"] in ("ConsoleProtocolError", "ControlError", "RunsError"), reply
            assert reply["error"]["message"]
            errors += 1
        if telem is not None:
            assert telem["health"]["samples"] == samples0, (i, msg[:200])
    # hostile uploads get an error and write nothing; the controller's valid one is kept
    for kind, name, body in (("target", "../escape.h5", b"x"), ("target", "x.exe", b"x"),
                             ("target", "garbage.h5", rng.bytes(500)), ("drive", ".hidden.csv", b"a,b"),
                             ("script", "t.csv", b"t,x"), ("target", "t.csv", b"not,a\nhistory")):
        code, out = _upload(console.url, welcome["client"], kind, name, body)
        assert code == 400 and not out["ok"], (name, out)
    code, out = _upload(console.url, "0" * 16, "target", "t.h5", b"")
    assert code == 403 and "unknown client" in out["error"]["message"]
    # an oversized frame closes that connection (the transport's limit), nothing else
    big, _ = _connect(stack, console.url, "big")
    big.send("x" * (1 << 17))
    with pytest.raises(ConnectionClosed):
        for _ in range(100):
            big.recv(10)
    after = _telemetry(viewer)
    assert after["state"] == "disarmed"
    assert after["health"]["samples"] == samples0              # not one sample exchanged with the rig
    assert max(abs(v) for v in after["legs"]) < 1e-4            # at home, m
    assert after["job"] is None                                 # no job ever started
    assert sorted(p.name for p in (console.folder / "runs").iterdir()) == ["targets"]
    assert sorted(p.name for p in (console.folder / "runs" / "targets").iterdir()) == ["short.h5"]
    assert errors > N_MESSAGES * 0.8
    # the console still answers and still obeys its controller: an upload it makes is listed
    source = console.folder / "runs" / "targets" / "short.h5"
    code, out = _upload(console.url, welcome["client"], "target", "uploaded.h5", source.read_bytes())
    assert code == 200 and out == {"ok": True, "name": "targets/uploaded.h5"}, out
    controller.send(json.dumps({"op": "runs", "id": "last"}))
    reply, _ = _reply(controller)
    assert reply["ok"] and reply["id"] == "last"
    assert {"targets/short.h5", "targets/uploaded.h5"} <= set(reply["result"]["runs"]["targets"])


def _upload(url: str, client: str, kind: str, name: str, body: bytes) -> tuple[int, dict]:
    import urllib.error
    import urllib.parse
    import urllib.request

    q = urllib.parse.urlencode({"kind": kind, "name": name, "client": client})
    req = urllib.request.Request(f"{url}api/upload?{q}", data=body, method="POST")
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def test_loopback_console_refuses_other_hosts_and_foreign_origins(console):
    """DNS rebinding (a site's name pointed at 127.0.0.1) gets 403; a foreign page may not control."""
    import http.client
    import urllib.parse

    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    u = urllib.parse.urlparse(console.url)
    for host in ("evil.example", f"evil.example:{u.port}", f"10.0.0.1:{u.port}"):
        c = http.client.HTTPConnection(u.hostname, u.port, timeout=10)
        c.request("GET", "/", headers={"Host": host})
        r = c.getresponse()
        assert r.status == 403 and b"loopback" in r.read(), host
        c.close()
    with pytest.raises(InvalidStatus):
        connect(f"ws://{u.hostname}:{u.port}/ws", additional_headers={"Host": "evil.example"},
                open_timeout=10).close()
    with connect(f"ws://{u.hostname}:{u.port}/ws", origin="http://evil.example", open_timeout=10) as ws:
        welcome = json.loads(ws.recv(10))
        assert welcome["origin_ok"] is False
        for op, args in (("control", {"take": True}), ("replicate", {"target": "bundled:IX"})):
            ws.send(json.dumps({"op": op, "id": op, "args": args}))
            reply, _ = _reply(ws)
            assert not reply["ok"] and "origin" in reply["error"]["message"], reply
