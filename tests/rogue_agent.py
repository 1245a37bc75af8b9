"""A misbehaving agent process for the forgery tests: a real agent node that tampers.

``python tests/rogue_agent.py --mode MODE --kind KIND --run RUN --name NAME --connect EP``
runs the reference agent (``agent.node.AgentNode`` around ``agent.endpoint``), except that
what it sends is altered as ``MODE`` says, each alteration signed with its own secret:

- ``price``: every acceptance names the offer at a higher price;
- ``replay``: the first signed ``Replies`` holding an acceptance is sent again for every
  later proposal (an acceptance of an earlier game);
- ``name``: its ``Replies`` name another agent (``--victim``) as their author;
- ``replay_end``: its first ``GameEndReply`` with a payment is sent again at every later
  game end (a payment of an earlier game);
- ``impersonate``: besides its own seat, it serves ``--victim``'s control key and accepts
  every proposal there, in the victim's name (what an active process can do in peer mode);
- ``hold``: every control query but its Welcome and the Shutdown is kept open, never
  answered nor finished (the world waits for each until its deadline);
- ``mute``: joins and answers, but never publishes an action (every step waits for it);
- ``dawdle``: answers each step, but only after ``DAWDLE_S`` (within the step deadline);
- ``flood``: every control query but its Welcome and the Shutdown gets ``FLOOD`` garbage
  replies on its own key before its real answer (an agent's own login can do this).
"""

from __future__ import annotations

import argparse
import sys
import threading

import msgspec
import zenoh

from agent.brain import build_agent
from agent.endpoint import AgentEndpoint
from agent.node import AgentNode
from protocol import codec, keys
from protocol.errors import ProtocolError
from protocol.messages import (
    Ack,
    GameEndReply,
    Kind,
    Message,
    OfferReply,
    Offers,
    Proposals,
    Reason,
    Replies,
    Shutdown,
    Welcome,
)
from protocol.zconfig import open_session, zenoh_config

MODES = ("price", "replay", "name", "replay_end", "impersonate", "hold", "mute", "dawdle",
         "flood")  # fmt: skip
DAWDLE_S = 0.3
FLOOD = 5000
SENT = (Replies, GameEndReply, Offers, Ack)


class Rogue(AgentEndpoint):
    def __init__(self, name: str, kind: Kind, mode: str, victim: str) -> None:
        super().__init__(name, kind, build_agent)
        self.mode, self.victim = mode, victim
        self.saved: bytes | None = None

    def _again(self, out: bytes, worth_keeping: bool) -> bytes:
        if self.saved is None:
            if worth_keeping:
                self.saved = out
            return out
        return self.saved

    def control(self, data: bytes) -> bytes:
        out = super().control(data)
        msg: Message = codec.decode(out, SENT)
        if isinstance(msg, Replies):
            if self.mode == "price":
                forged = tuple(
                    msgspec.structs.replace(
                        r, offer=msgspec.structs.replace(r.offer, price=r.offer.price + 1.0)
                    )
                    if r.accepted
                    else r
                    for r in msg.replies
                )
                return self._sign(msgspec.structs.replace(msg, replies=forged))
            if self.mode == "replay":
                return self._again(out, any(r.accepted for r in msg.replies))
            if self.mode == "name":
                return self._sign(msgspec.structs.replace(msg, agent=self.victim))
        if isinstance(msg, GameEndReply) and self.mode == "replay_end":
            return self._again(out, bool(msg.transfers))
        return out

    def accept_as_victim(self, data: bytes) -> bytes:
        """The forged answer on the victim's key: every offer accepted, in its name."""
        p = codec.decode(data, Proposals)
        replies = tuple(OfferReply(o, True, Reason.ACCEPTED) for o in p.offers)
        return codec.encode(Replies(p.run_id, p.game, self.victim, replies), secret=self.secret)


class RogueNode(AgentNode):
    """The reference node, but holding queries (``hold``) or never acting (``mute``)."""

    def __init__(self, session: zenoh.Session, run: str, rogue: Rogue) -> None:
        super().__init__(session, run, rogue)
        self.mode = rogue.mode
        self.held: list[zenoh.Query] = []  # never finished: the world sees no end

    def _on_control(self, query: zenoh.Query) -> None:
        if self.mode in ("hold", "flood"):
            try:
                codec.decode(
                    query.payload.to_bytes() if query.payload else b"", (Welcome, Shutdown)
                )
            except ProtocolError:
                if self.mode == "flood":
                    for _ in range(FLOOD):
                        query.reply(self._control_key, b"\x93garbage")
                    print("rogue: flooded a query", file=sys.stderr, flush=True)
                    super()._on_control(query)  # then its real answer
                    return
                self.held.append(query)
                print(f"rogue: holding query {len(self.held)}", file=sys.stderr, flush=True)
                return
        super()._on_control(query)

    def _on_states(self, sample: zenoh.Sample) -> None:
        if self.mode == "dawdle":  # the action, published DAWDLE_S later (no backlog)
            with self.lock:
                out = self.endpoint.states(sample.payload.to_bytes())
            if out is not None:
                threading.Timer(DAWDLE_S, self._act.put, [out]).start()
        elif self.mode != "mute":
            super()._on_states(sample)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", choices=MODES, required=True)
    ap.add_argument("--kind", choices=[k.value for k in Kind], required=True)
    ap.add_argument("--run", required=True)
    ap.add_argument("--name", required=True)
    ap.add_argument("--connect", required=True)
    ap.add_argument("--victim", default="")
    args = ap.parse_args()
    rogue = Rogue(args.name, Kind(args.kind), args.mode, args.victim)
    with open_session(zenoh_config(connect=[args.connect])) as session:
        node = RogueNode(session, args.run, rogue)
        extra = []
        if args.mode == "impersonate":
            key = keys.agent_control(args.run, args.victim)

            def serve(query: zenoh.Query) -> None:
                with query:
                    try:
                        payload = query.payload.to_bytes() if query.payload is not None else b""
                        query.reply(key, rogue.accept_as_victim(payload))
                    except ProtocolError:
                        return  # not a Proposals: leave the victim's other queries alone

            extra.append(session.declare_queryable(key, serve))
        node.install_signal_handlers()
        node.serve(join_timeout=60.0)
        for e in extra:
            e.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(main())
