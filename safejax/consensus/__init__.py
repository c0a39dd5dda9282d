"""Consensus over graphs.

============== ===============================================================================
``graphs``     weight matrices and the Ch. 3 assumption checks (Assumption 3.2.1, product
               invariance), the LiDGPR graph sequences of Sec. 3.5
``fodac``      FODAC dynamic average consensus (Ch. 3, eq. (3.6)): ``init`` / ``update``
``bounds``     its tracking-error and disagreement bounds
``max_consensus`` max-consensus and Floodset over time-varying graphs (Sec. 3.3.4)
``lexmin``     lexicographic min-consensus of whole entries (Ch. 5, FedGen's P2P Cloud)
============== ===============================================================================
"""

from safejax.consensus import bounds, fodac, graphs, lexmin
from safejax.consensus.bounds import disagreement_contraction, tracking_error_bound
from safejax.consensus.graphs import (
    check_product_invariance,
    check_weights,
    complete,
    connectivity_period,
    diameter,
    edge_sets,
    has_product_invariance,
    is_doubly_stochastic,
    is_periodically_strongly_connected,
    is_strongly_connected,
    lidgpr_alternating,
    lidgpr_pair_matrix,
    lidgpr_ring_matrix,
    lidgpr_sequence,
    metropolis_hastings,
    nondegeneracy_alpha,
    periodic,
    ring,
    transition_products,
    weights_at,
)
from safejax.consensus.max_consensus import floodset, max_consensus

__all__ = [
    "bounds",
    "check_product_invariance",
    "check_weights",
    "complete",
    "connectivity_period",
    "diameter",
    "disagreement_contraction",
    "edge_sets",
    "fodac",
    "floodset",
    "graphs",
    "has_product_invariance",
    "is_doubly_stochastic",
    "is_periodically_strongly_connected",
    "is_strongly_connected",
    "lexmin",
    "lidgpr_alternating",
    "lidgpr_pair_matrix",
    "lidgpr_ring_matrix",
    "lidgpr_sequence",
    "max_consensus",
    "metropolis_hastings",
    "nondegeneracy_alpha",
    "periodic",
    "ring",
    "tracking_error_bound",
    "transition_products",
    "weights_at",
]
