"""Wayformer (Nayakanti et al. 2023) as the paper's code has it (UniTraj / MF_aWTA `models/wayformer/`).

Early fusion, one token per input point:
- agents: the per-frame features [N, Tp, 39] of every agent, plus a copy of the predicted agent
  (agent 0) in front, as the official `ego_in` slot: N + 1 agent slots. Each frame goes through one
  Linear + SELU, then gets a learned per-slot agent embedding and a learned per-frame temporal embedding
  (both zero at init). The copy's frames all count as valid (as the official, whose ego mask is ones;
  its invalid frames hold zero features), so every sample has at least one token to attend to.
- map: every point [M * P, 29] through one Linear + SELU (no map position embedding).
A Perceiver encoder (192 latents cross-attend once to the valid tokens, then 2 self-attention layers)
and a Perceiver decoder (64 learned queries; 8 x cross-attention to the latents + self-attention)
follow (`perceiver.py`). The first `num_modes` queries go through one Linear(d, 5 T) for the
trajectories and one Linear(d, 1) for the mode logits. Input and output Linears: xavier-normal weights
(gain sqrt 2) and zero biases, as the official.

Inputs map one to one onto UniTraj's: `agent_feats` / `agent_mask` = `obj_trajs` / `obj_trajs_mask`
with the predicted agent at index 0 (`track_index_to_predict` = 0), `map_feats` / `map_mask` =
`map_polylines` / `map_polylines_mask` (same 39 / 29 feature layouts). Output channels per step:
mu_x, mu_y, log sigma_x, log sigma_y, rho, raw as the official head; the loss clips log sigma to
[-1.609, 5] and rho to [-0.5, 0.5] (unitraj_awta/losses/regression.py), as the official loss.

Not the official code's: only the valid map points are embedded and attended to (the padded ones are
masked out of the attention in the official network, so the outputs are the same up to float rounding;
it saves the work on padding).

`position_scale` (default 1 = the paper's raw metres) sets the length unit the network works in
(`units.LengthUnit`): length-valued input features are divided by it and the output positions
multiplied by it. The CPU-sized `model=wayformer_tiny` uses 10 m (docs/method.md §7.10).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from unitraj_awta.data.batch import Batch
from unitraj_awta.models.perceiver import PerceiverDecoder, PerceiverEncoder
from unitraj_awta.models.prediction import Prediction
from unitraj_awta.models.selection import select_top
from unitraj_awta.models.units import LengthUnit

Tensor = torch.Tensor


def xavier_linear(in_dim: int, out_dim: int) -> nn.Linear:
    """nn.Linear with the official Wayformer's init: xavier-normal weight (gain sqrt 2), zero bias."""
    layer = nn.Linear(in_dim, out_dim)
    nn.init.xavier_normal_(layer.weight, gain=math.sqrt(2.0))
    nn.init.zeros_(layer.bias)
    return layer


def pack_valid(x: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
    """Move the valid rows of every sample to the front and cut the all-padding tail.

    x [B, S, C], valid [B, S] bool -> (x [B, S', C], valid [B, S']) with S' the most valid rows of a sample.
    """
    length = int(valid.sum(1).max()) if valid.numel() else 0
    order = torch.argsort((~valid).to(torch.int8), dim=1, stable=True)[:, :length]
    return x.gather(1, order[..., None].expand(-1, -1, x.shape[-1])), valid.gather(1, order)


class Wayformer(nn.Module):
    """The paper's Wayformer (UniTraj's `method/wayformer.yaml` at the defaults: 15,184,685 parameters).

    Args:
        agent_feat_dim: per-frame agent feature width (data.agent_feat_dim, 39).
        map_feat_dim: per-point map feature width (data.map_feat_dim, 29).
        past_len, future_len: frames of history (incl. current) and of prediction.
        max_agents: agent slots of a sample (UniTraj's max_num_agents); the agent embedding has
            max_agents + 1 rows (the predicted agent's copy comes first).
        d_model, num_heads: width and heads of every attention.
        widening: feed-forward hidden width / d_model (4).
        num_latents: encoder latents (UniTraj's num_queries_enc, 192).
        num_encoder_layers: latent self-attention layers after the one cross-attention (2).
        num_decoder_layers: decoder (cross-attention, self-attention) layers (8).
        num_queries: decoder queries (num_queries_dec, 64); num_modes: the first ones decoded (6).
        dropout: on the attention weights (0.1).
        query_init_scale: std of the initial decoder queries (0.1).
        position_scale: metres per model unit of the length-valued inputs and the output positions
            (1.0 = raw metres, the paper's network).
    """

    def __init__(self, agent_feat_dim: int, map_feat_dim: int, past_len: int, future_len: int,
                 max_agents: int = 32, d_model: int = 256, num_heads: int = 4, widening: int = 4,
                 num_latents: int = 192, num_encoder_layers: int = 2, num_decoder_layers: int = 8,
                 num_queries: int = 64, num_modes: int = 6, dropout: float = 0.1, query_init_scale: float = 0.1,
                 position_scale: float = 1.0):
        super().__init__()
        if num_modes > num_queries:
            raise ValueError(f"num_modes={num_modes} > num_queries={num_queries}")
        self.agent_feat_dim, self.map_feat_dim = agent_feat_dim, map_feat_dim
        self.past_len, self.future_len, self.num_modes = past_len, future_len, num_modes
        self.max_agents = max_agents
        d = d_model
        # creation order as the official module, so that one seed gives the official weights
        self.map_in = xavier_linear(map_feat_dim, d)
        self.agent_in = xavier_linear(agent_feat_dim, d)
        self.encoder = PerceiverEncoder(num_latents, d, num_heads, num_encoder_layers, widening, dropout)
        self.decoder = PerceiverDecoder(num_queries, d, num_heads, num_decoder_layers, widening, dropout,
                                        query_init_scale=query_init_scale)
        self.agent_embed = nn.Parameter(torch.zeros(max_agents + 1, d))
        self.time_embed = nn.Parameter(torch.zeros(past_len, d))
        self.score_head = xavier_linear(d, 1)
        self.traj_head = xavier_linear(d, 5 * future_len)
        self.unit = LengthUnit(position_scale, agent_feat_dim, map_feat_dim, past_len)  # no parameters

    @property
    def queries(self) -> nn.Parameter:
        """[num_queries, d] the decoder's learned queries."""
        return self.decoder.queries

    def tokens(self, batch: Batch) -> tuple[Tensor, Tensor]:
        """Batch -> (tokens [B, S, d], valid [B, S]): (N + 1) x Tp agent tokens, then the valid map points."""
        feats, mask = batch.agent_feats, batch.agent_mask
        B, N, Tp, Fa = feats.shape
        if Fa != self.agent_feat_dim or Tp != self.past_len:
            raise ValueError(f"agent_feats [.., {Tp}, {Fa}] but the model was built for past_len="
                             f"{self.past_len}, agent_feat_dim={self.agent_feat_dim}")
        if N > self.max_agents:
            raise ValueError(f"batch has {N} agents per sample but the model was built for max_agents="
                             f"{self.max_agents} (set model.max_agents / data.sample.max_agents)")
        if batch.map_feats.shape[-1] != self.map_feat_dim:
            raise ValueError(f"map_feats has {batch.map_feats.shape[-1]} features per point but the model was "
                             f"built for map_feat_dim={self.map_feat_dim}")
        feats = self.unit.agents(feats)
        target = feats[:, :1] * mask[:, :1, :, None].to(feats.dtype)  # the copy's invalid frames are zero
        agents = torch.cat([target, feats], dim=1)  # [B, N + 1, Tp, Fa]
        agent_valid = torch.cat([torch.ones_like(mask[:, :1]), mask], dim=1)
        agent_tok = (F.selu(self.agent_in(agents)) + self.agent_embed[:N + 1, None, :]
                     + self.time_embed[None, :, :])
        Fm = batch.map_feats.shape[-1]
        points, point_valid = pack_valid(batch.map_feats.reshape(B, -1, Fm), batch.map_mask.reshape(B, -1))
        points = self.unit.map(points)
        map_tok = F.selu(self.map_in(points))
        tokens = torch.cat([agent_tok.reshape(B, (N + 1) * Tp, -1), map_tok.to(agent_tok.dtype)], dim=1)
        return tokens, torch.cat([agent_valid.reshape(B, -1), point_valid], dim=1)

    def forward(self, batch: Batch) -> Prediction:
        """Batch -> Prediction(trajs [B, num_modes, T, 5], logits [B, num_modes])."""
        tokens, valid = self.tokens(batch)
        latents = self.encoder(tokens, valid)
        out = self.decoder(latents)[:, :self.num_modes]
        pred = Prediction.from_queries(out, self.traj_head, self.score_head, self.future_len)
        pred.trajs = self.unit.positions_to_metres(pred.trajs)
        return pred

    def select_modes(self, pred: Prediction, k: int = 6) -> Prediction:
        """The k = num_modes decoded modes with softmax probabilities."""
        return select_top(pred, k)
