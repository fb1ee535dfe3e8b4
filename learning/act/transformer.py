"""DETR-style transformer (post-norm; positions added to queries and keys in every layer).

All tensors are batch-first: (B, L, D). Attention is ``Attention`` below: the fused kernel
(``scaled_dot_product_attention``) by default, or with ``fused=False`` the explicit
softmax(QK^T / sqrt(d)) V that the public ACT code runs (``nn.MultiheadAttention`` returning its
weights); both compute the same function from the same parameters, whose names are
``nn.MultiheadAttention``'s (``in_proj_weight``, ``in_proj_bias``, ``out_proj``), so checkpoints
saved before either existed load unchanged.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn
from torch.nn import functional


def _ffn(d: int, ff: int, dropout: float) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(d, ff), nn.ReLU(inplace=True), nn.Dropout(dropout), nn.Linear(ff, d)
    )


class Attention(nn.Module):
    """Multi-head attention with ``nn.MultiheadAttention``'s parameters and initialisation.

    ``forward(query, key, value, pad)``: (B, Lq, D), (B, Lk, D), (B, Lk, D) -> (B, Lq, D); pad
    (B, Lk) bool, True for keys to ignore. When ``query is key`` (self-attention with positions
    added to both) their projections are one matrix product.
    """

    def __init__(self, d: int, nheads: int, dropout: float, fused: bool) -> None:
        super().__init__()
        self.nheads, self.dropout, self.fused = nheads, dropout, fused
        self.in_proj_weight = nn.Parameter(torch.empty(3 * d, d))
        self.in_proj_bias = nn.Parameter(torch.zeros(3 * d))
        self.out_proj = nn.Linear(d, d)
        nn.init.xavier_uniform_(self.in_proj_weight)
        nn.init.zeros_(self.out_proj.bias)

    def _heads(self, x: Tensor) -> Tensor:
        b, n, d = x.shape
        return x.view(b, n, self.nheads, d // self.nheads).transpose(1, 2)

    def forward(
        self, query: Tensor, key: Tensor, value: Tensor, pad: Tensor | None = None
    ) -> Tensor:
        d = query.shape[-1]
        w, bias = self.in_proj_weight, self.in_proj_bias
        if query is key:
            q, k = functional.linear(query, w[: 2 * d], bias[: 2 * d]).chunk(2, dim=-1)
        else:
            q = functional.linear(query, w[:d], bias[:d])
            k = functional.linear(key, w[d : 2 * d], bias[d : 2 * d])
        v = functional.linear(value, w[2 * d :], bias[2 * d :])
        q, k, v = self._heads(q), self._heads(k), self._heads(v)
        p = self.dropout if self.training else 0.0
        keep = None if pad is None else ~pad[:, None, None, :]  # (B, 1, 1, Lk): True = attend
        if self.fused:
            out = functional.scaled_dot_product_attention(q, k, v, attn_mask=keep, dropout_p=p)
        else:
            scores = q @ k.transpose(-2, -1) / math.sqrt(q.shape[-1])
            if keep is not None:
                scores = scores.masked_fill(~keep, float("-inf"))
            out = functional.dropout(scores.softmax(dim=-1), p) @ v
        b, _, n, _ = out.shape
        return self.out_proj(out.transpose(1, 2).reshape(b, n, d))


class EncoderLayer(nn.Module):
    """Self-attention + feed-forward, each followed by dropout, residual and LayerNorm."""

    def __init__(self, d: int, nheads: int, ff: int, dropout: float, fused: bool) -> None:
        super().__init__()
        self.self_attn = Attention(d, nheads, dropout, fused)
        self.ffn = _ffn(d, ff, dropout)
        self.norm1, self.norm2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.drop1, self.drop2 = nn.Dropout(dropout), nn.Dropout(dropout)

    def forward(self, x: Tensor, pos: Tensor, pad: Tensor | None = None) -> Tensor:
        qk = x + pos
        x = self.norm1(x + self.drop1(self.self_attn(qk, qk, x, pad)))
        return self.norm2(x + self.drop2(self.ffn(x)))


class DecoderLayer(nn.Module):
    """Self-attention over queries, cross-attention to the memory, feed-forward (post-norm)."""

    def __init__(self, d: int, nheads: int, ff: int, dropout: float, fused: bool) -> None:
        super().__init__()
        self.self_attn = Attention(d, nheads, dropout, fused)
        self.cross_attn = Attention(d, nheads, dropout, fused)
        self.ffn = _ffn(d, ff, dropout)
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.drop1, self.drop2, self.drop3 = (nn.Dropout(dropout) for _ in range(3))

    def forward(self, tgt: Tensor, memory: Tensor, query_pos: Tensor, mem_key: Tensor) -> Tensor:
        """mem_key: memory + its positions (the same for every layer, added once)."""
        qk = tgt + query_pos
        tgt = self.norm1(tgt + self.drop1(self.self_attn(qk, qk, tgt)))
        a = self.cross_attn(tgt + query_pos, mem_key, memory)
        tgt = self.norm2(tgt + self.drop2(a))
        return self.norm3(tgt + self.drop3(self.ffn(tgt)))


class Encoder(nn.Module):
    """A stack of encoder layers (no final norm, as DETR with post-norm)."""

    def __init__(
        self, n: int, d: int, nheads: int, ff: int, dropout: float, fused: bool = True
    ) -> None:
        super().__init__()
        self.layers = nn.ModuleList(EncoderLayer(d, nheads, ff, dropout, fused) for _ in range(n))

    def forward(self, x: Tensor, pos: Tensor, pad: Tensor | None = None) -> Tensor:
        for layer in self.layers:
            x = layer(x, pos, pad)
        return x


class Decoder(nn.Module):
    """A stack of decoder layers plus a final LayerNorm; returns the LAST layer's output.

    (The public ACT code returns every layer's output and keeps index 0, the first layer's,
    so layers 2..N never receive a gradient. Here every layer contributes.)
    """

    def __init__(
        self, n: int, d: int, nheads: int, ff: int, dropout: float, fused: bool = True
    ) -> None:
        super().__init__()
        self.layers = nn.ModuleList(DecoderLayer(d, nheads, ff, dropout, fused) for _ in range(n))
        self.norm = nn.LayerNorm(d)

    def forward(self, query_pos: Tensor, memory: Tensor, mem_pos: Tensor) -> Tensor:
        tgt = torch.zeros_like(query_pos)
        mem_key = memory + mem_pos
        for layer in self.layers:
            tgt = layer(tgt, memory, query_pos, mem_key)
        return self.norm(tgt)
