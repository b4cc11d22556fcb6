"""A secured robot's bus over real Zenoh sessions: who is refused, what is not delivered.

The router is secured with a `minibus security init` directory of config/robot.yaml whose
ACL is the shipped config/zenoh/acl.json5. Attackers on the same host try what issue 10
saw succeed: forged feedback and stimuli (which changed the learned weights), ticks and
decisions.
"""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import pytest
import zenoh

from minibus.bus import Bus, BusSettings, open_session
from minibus.bus.keys import Keys
from minibus.bus.schemas import Decision, Feedback, Stimulus, Vocabulary
from minibus.bus.secdir import OPERATOR
from minibus.config.paths import REPO_ROOT
from minibus.errors import UserError
from minibus.testing import Recorder, Router, free_port, poll_until, sync

VOCAB = Vocabulary(
    stimuli=frozenset({"lights_off", "broccoli", "water", "user"}), actions=frozenset({"sleep", "eat", "drink", "play"})
)
K = Keys("mini")


async def _bus(router: Router, identity: str) -> Bus:
    bus = Bus(router.session(identity), "mini", VOCAB)
    await bus.start()
    router._buses.append(bus)  # closed with the router
    return bus


def _forge(bus: Bus, n: int = 10) -> None:
    """What an attacker publishes: huge rewards, a stimulus, ticks and decisions."""
    for i in range(n):
        bus.publish(K.feedback(), Feedback(gesture="caress", reward=1000.0, step=i))
        bus.publish_raw(K.feedback(), Feedback(gesture="caress", reward=999.0, step=i).model_dump_json())
        bus.publish(K.stimulus("broccoli"), Stimulus(name="broccoli", present=True, step=i))
        bus.publish(K.decision(), Decision(step=10**6 + i, t=0.0, action="eat", reason="forged", intensity=9.0))


async def test_wrong_service_certificate_delivers_nothing_while_the_owners_get_through(security_dir):
    async with Router(security=security_dir, vocabulary=VOCAB) as router:
        assert router.endpoint.startswith("tls/")
        dopamine = await _bus(router, "dopamine")  # reads feedback and stimuli
        eat = await _bus(router, "eat")  # reads decisions
        feedback = await Recorder(dopamine, K.feedback(), Feedback).start()
        stimuli = await Recorder(dopamine, K.stimulus("*"), Stimulus).start()
        decisions = await Recorder(eat, K.decision(), Decision).start()
        eavesdropper = await Recorder(await _bus(router, "leds"), K.feedback(), Feedback).start()

        for attacker in ("leds", "homeostasis", "users"):  # valid certificates of other services
            bus = await _bus(router, attacker)
            _forge(bus)
            await sync(bus)
        operator = await _bus(router, OPERATOR)  # may inject feedback and stimuli, never decisions
        operator.publish(K.decision(), Decision(step=5, t=0.0, action="eat", reason="forged", intensity=9.0))
        await sync(operator)

        perception, arbiter = await _bus(router, "perception"), await _bus(router, "arbiter")
        perception.publish(K.feedback(), Feedback(gesture="hit", reward=-2.0))
        perception.publish(K.stimulus("water"), Stimulus(name="water", present=True))
        operator.publish(K.feedback(), Feedback(gesture="caress", reward=3.0))
        arbiter.publish(K.decision(), Decision(step=1, t=1.0, action="drink", reason="deficit", intensity=1.0))
        await feedback.wait_for(2)
        await stimuli.wait_for(1)
        await decisions.wait_for(1)
        await asyncio.sleep(0.3)  # anything forged still in flight arrives meanwhile
        assert sorted(m.reward for m in feedback.messages) == [-2.0, 3.0]
        assert [m.name for m in stimuli.messages] == ["water"]
        assert [(m.action, m.step) for m in decisions.messages] == [("drink", 1)]
        assert len(eavesdropper) == 0  # the router delivers feedback only to who reads it


async def test_no_certificate_or_another_ca_is_refused(security_dir, other_ca_dir):
    async with Router(security=security_dir, vocabulary=VOCAB) as router:
        dopamine = await _bus(router, "dopamine")
        feedback = await Recorder(dopamine, K.feedback(), Feedback).start()
        no_cert = BusSettings(mode="client", connect=[router.endpoint])
        with pytest.raises(UserError, match="no Zenoh router reachable"):
            open_session(no_cert)
        plain_tcp = BusSettings(mode="client", connect=[router.endpoint.replace("tls/", "tcp/")])
        with pytest.raises(UserError):
            open_session(plain_tcp)
        other = BusSettings(mode="client", connect=[router.endpoint], security=other_ca_dir)
        for identity in (OPERATOR, "supervisor"):
            with pytest.raises(UserError, match="accepts identity"):
                open_session(other, identity=identity)
        # the robot's own sessions are still served
        (await _bus(router, "perception")).publish(K.feedback(), Feedback(gesture="hit", reward=-1.0))
        await feedback.wait_for(1)


def test_shipped_tls_example_authenticates_every_session(security_dir, other_ca_dir):
    """config/zenoh/tls.json5 only encrypted (any holder of the CA certificate got in); now
    it demands a client certificate of the robot's CA."""
    text = (REPO_ROOT / "config" / "zenoh" / "tls.json5").read_text().replace("/zenoh/security", security_dir)
    conf = zenoh.Config.from_json5(text)
    port = free_port()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    router = zenoh.open(conf)
    sessions = []
    try:
        ca_only = BusSettings(
            mode="client",
            connect=[f"tls/127.0.0.1:{port}"],
            zenoh={"transport/link/tls/root_ca_certificate": f"{security_dir}/ca.pem"},
        )
        with pytest.raises(UserError):
            open_session(ca_only)
        other = BusSettings(mode="client", connect=[f"tls/127.0.0.1:{port}"], security=other_ca_dir)
        with pytest.raises(UserError):
            open_session(other, identity=OPERATOR)
        good = BusSettings(mode="client", connect=[f"tls/127.0.0.1:{port}"], security=security_dir)
        sessions.append(open_session(good, identity=OPERATOR))
    finally:
        for s in sessions:
            s.close()
        router.close()


async def test_user_password_auth_refuses_strangers_and_limits_each_user(usrpwd_dir):
    async with Router(security=usrpwd_dir, vocabulary=VOCAB) as router:
        assert router.endpoint.startswith("tcp/")
        dopamine = await _bus(router, "dopamine")
        feedback = await Recorder(dopamine, K.feedback(), Feedback).start()
        with pytest.raises(UserError):
            open_session(BusSettings(mode="client", connect=[router.endpoint]))
        guess = {"transport/auth/usrpwd/user": "perception", "transport/auth/usrpwd/password": "guess"}
        with pytest.raises(UserError):
            open_session(BusSettings(mode="client", connect=[router.endpoint], zenoh=guess))
        leds = await _bus(router, "leds")
        _forge(leds)
        await sync(leds)
        (await _bus(router, "perception")).publish(K.feedback(), Feedback(gesture="hit", reward=-2.0))
        await feedback.wait_for(1)
        await asyncio.sleep(0.3)  # no forgery comes: an absence is waited for with time
        assert [m.reward for m in feedback.messages] == [-2.0]
        assert Path(usrpwd_dir, "router-passwords.txt").stat().st_mode & 0o077 == 0


def test_generated_zenohd_config_serves_the_robot_and_refuses_forgeries(security_dir):
    """DIR/router.json5 is what docker/compose.yaml gives zenohd: run a router on it (listen
    moved to a free loopback port) and check authentication and the ACL hold."""
    conf = zenoh.Config.from_file(str(Path(security_dir) / "router.json5"))
    port = free_port()
    conf.insert_json5("listen/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    router = zenoh.open(conf)
    settings = BusSettings(mode="client", connect=[f"tcp/127.0.0.1:{port}"], security=security_dir)
    sessions = [open_session(settings, identity=name) for name in ("dopamine", "leds", "perception")]
    try:
        with pytest.raises(UserError):
            open_session(BusSettings(mode="client", connect=[f"tls/127.0.0.1:{port}"]))
        got: list[str] = []
        sessions[0].declare_subscriber(K.feedback(), lambda sample: got.append(sample.payload.to_string()))
        import time

        watch = sessions[2].declare_publisher(K.feedback())  # the route of the authorised one
        poll_until(lambda: watch.matching_status.matching, 5, "the route to the subscriber", interval=0.02)
        watch.undeclare()
        for i in range(10):
            sessions[1].put(K.feedback(), f"forged {i}")
        sessions[2].put(K.feedback(), "perceived")
        poll_until(lambda: "perceived" in got, 3, "the authorised feedback", seen=lambda: got, interval=0.02)
        time.sleep(0.2)  # no forgery comes: an absence is waited for with time
        assert got == ["perceived"]
    finally:
        for s in sessions:
            s.close()
        router.close()


async def test_publishing_an_undeclared_key_is_warned_once(router):
    """The ACL comes from the declarations: a key published without being declared would be
    dropped by a secured router, so the service says so (once per key)."""
    from structlog.testing import capture_logs

    from minibus.bus.schemas import Expression, Tick
    from minibus.testing import ServiceHarness
    from minibus.testing.demo import Talker

    class Forgetful(Talker):
        def publications(self) -> list[str]:
            return []

    async with ServiceHarness(router) as h:
        heard = await h.record(h.keys.expression(), Expression)
        with capture_logs() as logs:
            await h.start(h.service(Talker, "talker"), h.service(Forgetful, "forgetful"))
            for step in range(3):
                h.tick(Tick(step=step, t=float(step), dt=1.0, mode="sim", phase=0))
            await heard.wait_for(6)
        warned = [e for e in logs if e["event"] == "publish_undeclared"]
        assert [(e["service"], e["key"]) for e in warned] == [("forgetful", "mini/mini/expression")]
