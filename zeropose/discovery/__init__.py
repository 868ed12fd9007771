"""Discovery: class-agnostic proposals, association to prompted objects, NMS, 3D gate."""

from zeropose.discovery.base import PROPOSAL_BACKENDS, Proposal, ProposalBackend, create_proposal_backend

__all__ = ["PROPOSAL_BACKENDS", "Proposal", "ProposalBackend", "create_proposal_backend"]
