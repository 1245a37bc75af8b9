"""The join handshake's content: what the world tells each agent about the domain.

The public model is everything an agent may know: rewards, terminals, where each move
could land (geometry), its own start distribution, and the τ rows it knows a priori
(its expertise; none for a naive observer). τ itself never leaves the world otherwise.
"""

from __future__ import annotations

import zlib

import numpy as np
import scipy.sparse as sp

from mdp.domain import Domain
from protocol.messages import PublicModel
from world_server.game import start_states


def public_model(
    domain: Domain, role: str, *, gamma: float, max_steps: int, start_role: str = ""
) -> PublicModel:
    """The public model of ``domain`` for an agent playing ``role``."""
    m = domain.mdp(role)
    known_rows = np.asarray(domain.known_rows(role), dtype=bool)
    known = sp.csr_array(sp.diags_array(known_rows.astype(np.float64)) @ m.T)
    known.eliminate_zeros()
    starts, probs = start_states(domain, role, start_role)
    n_cells = domain.n_cells
    cell_bit = np.array(
        [domain.lift(role, 0, c) // n_cells for c in range(n_cells)], dtype=np.int64
    )
    return PublicModel(
        domain=domain.name,
        role=role,
        R=np.asarray(m.R, dtype=np.float64),
        terminal=np.asarray(m.terminal, dtype=bool),
        support=domain.support(role),
        start_states=np.asarray(starts, dtype=np.int64),
        start_probs=np.asarray(probs, dtype=np.float64),
        known=known,
        known_rows=known_rows,
        cells=np.asarray(domain.cells, dtype=np.int64),
        cell_bit=cell_bit,
        shape=domain.shape,
        gamma=gamma,
        max_steps=max_steps,
    )


def derive_seed(master: int, name: str) -> int:
    """The seed of one stream (``world`` or an agent's name) under a run's master seed.

    Streams are keyed by name, not by position, so adding an agent never shifts another
    agent's randomness, and the conditions of one seed share the world's stream.
    """
    key = zlib.crc32(name.encode("utf-8"))
    state = np.random.SeedSequence(entropy=master, spawn_key=(key,)).generate_state(2)
    return int(state[0]) | (int(state[1]) << 32)
