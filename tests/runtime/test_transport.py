"""The in-memory and the zenoh transports: pub/sub, queries, liveliness, closing."""

from __future__ import annotations

import socket
import subprocess
import sys
import textwrap
import time

import pytest

from rhodec_mav.runtime.transport import (
    MemoryBus,
    TransportError,
    ZenohTransport,
    check_endpoint,
    key_matches,
)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(cond, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return False


def test_key_matching():
    assert key_matches("a/*/c", "a/b/c")
    assert not key_matches("a/*/c", "a/b/d/c")
    assert key_matches("a/**", "a/b/d/c")
    assert key_matches("a/**/c", "a/c")
    assert not key_matches("a/b", "a/b/c")


def test_memory_transport():
    bus = MemoryBus()
    a, b = bus.transport(), bus.transport()
    got, live = [], []
    a.subscribe("r/*/h", lambda k, p: got.append((k, p)))
    a.queryable("r/*/q", lambda k, p: b"answer:" + p)
    b.put("r/1/h", b"x")
    b.put("r/1/other", b"y")
    assert got == [("r/1/h", b"x")]
    assert b.query("r/2/q", b"hi") == [("r/2/q", b"answer:hi")]
    tok = b.declare_token("r/alive/1")
    a.subscribe_liveliness("r/alive/*", lambda k, alive: live.append((k, alive)))
    assert live == [("r/alive/1", True)]
    assert a.alive("r/alive/*") == ["r/alive/1"]
    tok.undeclare()
    assert live[-1] == ("r/alive/1", False)
    with b:
        b.declare_token("r/alive/2")
    assert a.alive("r/alive/*") == []  # closing a transport drops its tokens
    a.close()
    a.close()
    b.put("r/1/h", b"z")
    assert len(got) == 1


def test_endpoint_validation():
    assert check_endpoint("tcp/127.0.0.1:7447")
    for bad in ("127.0.0.1:7447", "tcp/127.0.0.1", "foo/x:1"):
        with pytest.raises(TransportError):
            check_endpoint(bad)
    with pytest.raises(TransportError):
        ZenohTransport(config_file="/nonexistent/zenoh.json5")


def test_zenoh_peers_on_loopback():
    ep = f"tcp/127.0.0.1:{free_port()}"
    got, live = [], []
    with ZenohTransport(listen=[ep]) as gcs, ZenohTransport(connect=[ep]) as agent:
        gcs.subscribe("rhodec/t/agent/*/history", lambda k, p: got.append((k, p)))
        gcs.queryable("rhodec/t/agent/*/policy", lambda k, p: b"policy for " + k.encode())
        gcs.subscribe_liveliness("rhodec/t/alive/*", lambda k, a: live.append((k, a)))
        tok = agent.declare_token("rhodec/t/alive/1")
        assert wait_for(lambda: ("rhodec/t/alive/1", True) in live)
        assert wait_for(lambda: (agent.put("rhodec/t/agent/1/history", b"h"), bool(got))[1])
        assert got[0] == ("rhodec/t/agent/1/history", b"h")
        replies = agent.query("rhodec/t/agent/1/policy", timeout=2.0)
        assert replies == [("rhodec/t/agent/1/policy", b"policy for rhodec/t/agent/1/policy")]
        assert gcs.alive("rhodec/t/alive/*", timeout=1.0) == ["rhodec/t/alive/1"]
        tok.undeclare()
        assert wait_for(lambda: ("rhodec/t/alive/1", False) in live)


def test_interpreter_exits_with_a_callback_subscriber():
    """A process using the transport as a context manager exits promptly."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    code = textwrap.dedent(f"""
        from rhodec_mav.runtime.transport import ZenohTransport
        with ZenohTransport(listen=["{ep}"]) as t:
            t.subscribe("a/**", lambda k, p: None)
            t.queryable("a/q", lambda k, p: b"x")
            t.declare_token("a/alive/1")
        print("closed")
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=20, cwd=str(__import__("pathlib").Path(__file__).parents[2]))
    assert out.returncode == 0 and "closed" in out.stdout
