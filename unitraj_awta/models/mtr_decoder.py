"""MTR's motion decoder: intention-point queries, per-layer agent and (dynamically collected) map
cross-attention, per-layer GMM + velocity heads, and the dense future head for context agents."""

from __future__ import annotations

import torch
from torch import nn

from unitraj_awta.models.layers import FeedForward, attend, merge_heads, mlp, sine_embedding, split_heads

Tensor = torch.Tensor


class QueryDecoderLayer(nn.Module):
    """MTR's (Conditional-DETR style) decoder layer, post-norm.

    Self-attention among the queries (content + query position); cross-attention in which every head's
    query is [content + projected query position ; projected sine embedding of the query's current
    centre] and its key [content + projected key position ; projected key position]; feed-forward.
    The query / key positions are added to the contents in every layer: MTR builds its decoder layers
    with `keep_query_pos=True` (one `ca_q_pos` projection per layer, as its parameter count shows).
    The attention projections have no in-projection of their own (MTR's `without_weight`); the two
    output projections start with zero bias, as MTR's attention modules.
    """

    def __init__(self, dim: int, num_heads: int, ff_dim: int, dropout: float):
        super().__init__()
        self.num_heads, self.dropout = num_heads, dropout
        def lin() -> nn.Linear:
            return nn.Linear(dim, dim)

        self.sa_q_content, self.sa_q_pos, self.sa_k_content, self.sa_k_pos = lin(), lin(), lin(), lin()
        self.sa_v, self.sa_out = lin(), lin()
        self.ca_q_content, self.ca_q_pos, self.ca_k_content, self.ca_k_pos = lin(), lin(), lin(), lin()
        self.ca_v, self.ca_q_sine, self.ca_out = lin(), lin(), lin()
        for out in (self.sa_out, self.ca_out):
            nn.init.zeros_(out.bias)
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(dim), nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.ff = FeedForward(dim, ff_dim, dropout=dropout)
        self.drop = nn.Dropout(dropout)

    def forward(self, content: Tensor, query_pos: Tensor, query_sine: Tensor, memory: Tensor,
                memory_pos: Tensor, mask: Tensor) -> Tensor:
        """content / query_pos / query_sine [B, Q, d], memory / memory_pos [B, S, d],
        mask [B, Q|1, S] bool -> [B, Q, d]."""
        h = self.num_heads
        p = self.dropout if self.training else 0.0  # on the attention weights, as MTR
        q = split_heads(self.sa_q_content(content) + self.sa_q_pos(query_pos), h)
        k = split_heads(self.sa_k_content(content) + self.sa_k_pos(query_pos), h)
        v = split_heads(self.sa_v(content), h)
        x = self.norm1(content + self.drop(self.sa_out(merge_heads(attend(q, k, v, dropout_p=p)))))

        k_pos = self.ca_k_pos(memory_pos)
        q = self.ca_q_content(x) + self.ca_q_pos(query_pos)
        k = self.ca_k_content(memory) + k_pos
        q = torch.cat([split_heads(q, h), split_heads(self.ca_q_sine(query_sine), h)], dim=-1)
        k = torch.cat([split_heads(k, h), split_heads(k_pos, h)], dim=-1)
        v = split_heads(self.ca_v(memory), h)
        x = self.norm2(x + self.drop(self.ca_out(merge_heads(attend(q, k, v, mask, dropout_p=p)))))
        return self.norm3(x + self.drop(self.ff(x)))


class DenseFutureHead(nn.Module):
    """Single-mode future of every agent, fed back into the agent features (MTR).

    Computed on the valid agents only (as MTR): a batch norm in the head must not see padding."""

    def __init__(self, dim: int, future_len: int, traj_scale: float = 1.0, norm: str = "batch"):
        super().__init__()
        self.future_len = future_len
        self.register_buffer("channel_scale", channel_scale(traj_scale), persistent=False)
        self.pos_mlp = mlp([2, dim, dim, dim], norm=False)
        self.head = mlp([2 * dim, dim, dim, future_len * 7], norm=norm)
        self.future_mlp = mlp([4 * future_len, dim, dim, dim], norm=False)
        self.fusion = mlp([2 * dim, dim, dim, dim], norm=False)

    def forward(self, feat: Tensor, pos: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
        """feat [B, N, d], pos [B, N, 2], valid [B, N] -> (feat [B, N, d], dense [B, N, T, 7]), 0 if invalid."""
        B, N, d = feat.shape
        rows = valid.reshape(-1).nonzero().squeeze(1)  # [n] valid agents
        f, p = feat.reshape(B * N, d).index_select(0, rows), pos.reshape(B * N, 2).index_select(0, rows)
        out = self.head(torch.cat([self.pos_mlp(p), f], dim=-1))
        out = out.view(-1, self.future_len, 7) * self.channel_scale.to(out.dtype)
        xy = out[..., 0:2] + p[:, None, :]  # offsets from the current position, in >= pos precision
        rest = out[..., 2:].to(xy.dtype)
        traj = torch.cat([xy, rest], dim=-1)
        future = torch.cat([xy, rest[..., 3:5]], dim=-1).flatten(1)  # x, y, vx, vy
        f = self.fusion(torch.cat([f, self.future_mlp(future.to(f.dtype))], dim=-1))
        dense = traj.new_zeros(B * N, self.future_len, 7).index_copy(0, rows, traj).view(B, N, self.future_len, 7)
        feat = feat.new_zeros(B * N, f.shape[-1]).index_copy(0, rows, f.to(feat.dtype)).view(B, N, -1)
        return feat, dense


def channel_scale(traj_scale: float) -> Tensor:
    """[7] output multipliers: metres and m/s in units of `traj_scale`, log sigma and rho as they are.

    The heads end in a Linear after a LayerNorm, so their raw outputs start O(1); futures reach ~100 m,
    and a short (CPU) run does not have the steps to grow the last weights that far. A scale of ~10 m
    reparameterises the output without changing what the model can express (1.0 = the paper's MTR)."""
    s = float(traj_scale)
    return torch.tensor([s, s, 1.0, 1.0, 1.0, s, s])


@torch.no_grad()
def nearest_to_waypoints(map_pos: Tensor, map_valid: Tensor, waypoints: Tensor, k: int,
                         max_elems: int = 1 << 24) -> Tensor:
    """The k polylines closest to any waypoint of each query.

    Args:
        map_pos: [B, M, 2] polyline centres; map_valid: [B, M].
        waypoints: [B, Q, W, 2] each query's current trajectory (or its anchor, W = 1).
        max_elems: distance entries computed at once (bounds memory for 64 queries x 60 steps).
    Returns:
        [B, Q, M] bool, True for the (at most k) nearest valid polylines.
    """
    B, Q, W, _ = waypoints.shape
    M = map_pos.shape[1]
    pos = map_pos.float()
    wp = waypoints.float()
    step = max(1, max_elems // max(1, B * Q * M))
    dist = None
    for t in range(0, W, step):
        chunk = wp[:, :, t:t + step]
        d = torch.cdist(chunk.reshape(B, -1, 2), pos).view(B, Q, chunk.shape[2], M).amin(2)
        dist = d if dist is None else torch.minimum(dist, d)
    if dist is None:
        raise ValueError(f"waypoints {tuple(waypoints.shape)}: no waypoint (W = 0)")
    dist = dist.masked_fill(~map_valid[:, None, :], float("inf"))
    k = min(k, M)
    top, idx = dist.topk(k, dim=-1, largest=False)
    mask = torch.zeros(B, Q, M + 1, dtype=torch.bool, device=map_pos.device)
    idx = torch.where(torch.isfinite(top), idx, torch.full_like(idx, M))
    return mask.scatter_(-1, idx, True)[..., :M]


class MTRDecoder(nn.Module):
    """Queries from intention points -> per-layer multimodal trajectories.

    Args:
        in_dim: encoder token width.
        future_len: predicted steps.
        dim: query width (MTR 512); map_dim: width of the map cross-attention (MTR 256).
        num_layers, num_heads: decoder layers and heads (ff width 4 x).
        num_base_polylines: polylines nearest `map_center_offset` that every query sees;
        num_waypoint_polylines: polylines nearest each query's current trajectory, added per layer.
        traj_scale: metres per unit of the regression heads' raw output (see `channel_scale`).
        num_queries, query_init: 'zeros' = MTR's zero initial query content; 'random' = a learned
            [num_queries, dim] content, initialised N(0, 1).
        mlp_norm: norm of the query, fusion, head and dense-future MLPs: "batch" (MTR's BatchNorm over the
            B * K query rows) or "layer". Batch norm also amplifies what varies little across the batch
            but differs between the queries of a sample; LayerNorm does not.
        detach_query_center: False (MTR's code): the next layer's query centre, a layer's predicted
            endpoint, passes gradient back through its sine embedding, so the later layers' losses also
            train that one step as an attention feature (docs/method.md §7.10). True stops that gradient:
            the endpoint is then trained by its own layer's loss only, like the other 59 steps.
    """

    map_center_offset: Tensor  # [2] buffer, metres
    channel_scale: Tensor  # [7] buffer (`channel_scale`)

    def __init__(self, in_dim: int, future_len: int, dim: int = 512, map_dim: int = 256, num_layers: int = 6,
                 num_heads: int = 8, dropout: float = 0.1, num_base_polylines: int = 256,
                 num_waypoint_polylines: int = 128, map_center_offset: tuple[float, float] = (30.0, 0.0),
                 traj_scale: float = 1.0, num_queries: int = 6, query_init: str = "zeros",
                 mlp_norm: str = "batch", detach_query_center: bool = False):
        super().__init__()
        self.dim, self.map_dim, self.future_len = dim, map_dim, future_len
        self.detach_query_center = bool(detach_query_center)
        if query_init not in ("zeros", "random"):
            raise ValueError(f"query_init must be 'zeros' (MTR) or 'random', got {query_init!r}")
        # MTR starts every query's content at zero: the queries then differ only through their
        # intention-point embeddings in the attention logits, and at init their trajectories nearly
        # coincide (prediction-assigned losses can hardly tell them apart). 'random' learns a per-query
        # content from N(0, 1) instead, as Wayformer's learned queries (MF_aWTA's `random_init`, off in
        # the paper, learns the query-position input instead).
        self.query_content = nn.Parameter(torch.randn(num_queries, dim)) if query_init == "random" else None
        self.num_base, self.num_waypoint = num_base_polylines, num_waypoint_polylines
        self.register_buffer("map_center_offset", torch.tensor(map_center_offset, dtype=torch.float32),
                             persistent=False)
        self.in_proj_center = mlp([in_dim, dim, dim], norm=False)
        self.in_proj_agent = mlp([in_dim, dim, dim], norm=False)
        self.in_proj_map = mlp([in_dim, map_dim, map_dim], norm=False)
        self.dense = DenseFutureHead(dim, future_len, traj_scale, mlp_norm)
        self.register_buffer("channel_scale", channel_scale(traj_scale), persistent=False)
        self.query_mlp = mlp([dim, dim, dim], norm=mlp_norm)
        self.agent_layers = nn.ModuleList(QueryDecoderLayer(dim, num_heads, 4 * dim, dropout)
                                          for _ in range(num_layers))
        self.map_layers = nn.ModuleList(QueryDecoderLayer(map_dim, num_heads, 4 * map_dim, dropout)
                                        for _ in range(num_layers))
        if map_dim != dim:
            self.map_query_content = nn.ModuleList(nn.Linear(dim, map_dim) for _ in range(num_layers))
            self.map_query_pos: nn.Module = nn.Linear(dim, map_dim)
        else:
            self.map_query_content = nn.ModuleList(nn.Identity() for _ in range(num_layers))
            self.map_query_pos = nn.Identity()
        self.fusion = nn.ModuleList(mlp([2 * dim + map_dim, dim, dim], norm=mlp_norm) for _ in range(num_layers))
        self.reg_heads = nn.ModuleList(mlp([dim, dim, dim, future_len * 7], norm=mlp_norm) for _ in range(num_layers))
        self.cls_heads = nn.ModuleList(mlp([dim, dim, dim, 1], norm=mlp_norm) for _ in range(num_layers))

    def base_polylines(self, map_pos: Tensor, map_valid: Tensor) -> Tensor:
        """[B, 1, M] bool: the num_base polylines nearest the map centre offset, seen by every query."""
        centre = self.map_center_offset.to(map_pos.device)[None, None, None, :].expand(map_pos.shape[0], 1, 1, 2)
        return nearest_to_waypoints(map_pos, map_valid, centre, self.num_base)

    def forward(self, enc: dict[str, Tensor], anchors: Tensor) -> dict[str, object]:
        """enc: `MTREncoder` output; anchors [B, K, 2] intention points.

        Returns dict: layer_trajs (list of [B, K, T, 7]), layer_logits (list of [B, K]),
        dense_future [B, N, T, 7].
        """
        agent_valid, map_valid = enc["agent_valid"], enc["map_valid"]
        agent_pos, map_pos = enc["agent_pos"], enc["map_pos"]
        center = self.in_proj_center(enc["agent"][:, 0])
        agent = self.in_proj_agent(enc["agent"]) * agent_valid.unsqueeze(-1).to(center.dtype)
        road = self.in_proj_map(enc["map"]) * map_valid.unsqueeze(-1).to(center.dtype)
        agent, dense = self.dense(agent, agent_pos, agent_valid)

        B, K, _ = anchors.shape
        dtype = agent.dtype
        query_pos = self.query_mlp(sine_embedding(anchors, self.dim).to(dtype))
        map_query_pos = self.map_query_pos(query_pos)
        agent_pos_embed = sine_embedding(agent_pos, self.dim).to(dtype)
        map_pos_embed = sine_embedding(map_pos, self.map_dim).to(dtype)
        agent_mask = agent_valid[:, None, :]
        base = self.base_polylines(map_pos, map_valid)
        center = center[:, None, :].expand(B, K, -1)

        if self.query_content is None:
            content = torch.zeros(B, K, self.dim, device=anchors.device, dtype=dtype)
        else:
            content = self.query_content.to(dtype)[None].expand(B, -1, -1)
        query_center = anchors  # [B, K, 2]: anchor, then each layer's predicted endpoint
        waypoints = anchors[:, :, None, :]  # [B, K, W, 2]
        layer_trajs, layer_logits = [], []
        for i in range(len(self.agent_layers)):
            agent_out = self.agent_layers[i](content, query_pos, sine_embedding(query_center, self.dim).to(dtype),
                                             agent, agent_pos_embed, agent_mask)
            map_mask = base | nearest_to_waypoints(map_pos, map_valid, waypoints, self.num_waypoint)
            map_out = self.map_layers[i](self.map_query_content[i](content), map_query_pos,
                                         sine_embedding(query_center, self.map_dim).to(dtype),
                                         road, map_pos_embed, map_mask)
            content = self.fusion[i](torch.cat([center, agent_out, map_out], dim=-1))
            trajs = self.reg_heads[i](content).view(B, K, self.future_len, 7) * self.channel_scale.to(dtype)
            logits = self.cls_heads[i](content).squeeze(-1)
            layer_trajs.append(trajs)
            layer_logits.append(logits)
            waypoints = trajs[..., 0:2].detach()
            query_center = trajs[:, :, -1, 0:2]
            if self.detach_query_center:
                query_center = query_center.detach()
        return {"layer_trajs": layer_trajs, "layer_logits": layer_logits, "dense_future": dense}
