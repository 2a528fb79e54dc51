"""The official NeRF-H field exactly: NeRF-W MLPs (coarse + fine), 8 x 128, skip at 4, 64 + 64 samples.

Architecture (``NeRFW`` with ``NeRFH=True``; see ``reference/dfnet-official-code.md`` section 2.2):
xyz encoded with 10 frequencies (63-D), the unit view direction with 4 (27-D); 8 Linear+ReLU layers of
width 128, the 5th taking ``[xyz_emb, h]`` (191); ``static_sigma`` Linear(128, 1)+Softplus;
``xyz_encoding_final`` Linear(128, 128); ``dir_encoding`` Linear(128 + 27 + a, 64)+ReLU (a = 0 coarse,
50 fine); ``static_rgb`` Linear(64, 3)+Sigmoid; fine only: a transient branch of 4 Linear(->64)+ReLU on
``[xyz_encoding_final, t_emb]`` (148) with heads ``transient_sigma`` (Softplus), ``transient_rgb``
(Sigmoid), ``transient_beta`` (Softplus). Both nets are initialised under seed 0, as the official code.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from dfnet.models.nerfh.appearance import Appearance
from dfnet.models.nerfh.field import RadianceField
from dfnet.rendering import FieldOutput, positional_encoding, positional_encoding_dim

XYZ_FREQS, DIR_FREQS = 10, 4


class NerfW(nn.Module):
    """One NeRF-W MLP (``coarse``: static only; ``fine``: with appearance and transient inputs)."""

    def __init__(
        self,
        *,
        depth: int = 8,
        width: int = 128,
        skips: tuple[int, ...] = (4,),
        in_a: int = 0,
        in_t: int = 0,
        transient: bool = False,
        transient_width: int = 64,
        transient_depth: int = 4,
    ):
        super().__init__()
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(0)
            self.in_xyz = positional_encoding_dim(3, XYZ_FREQS)
            self.in_dir = positional_encoding_dim(3, DIR_FREQS)
            self.skips = skips
            layers = []
            for i in range(depth):
                n_in = self.in_xyz if i == 0 else width + (self.in_xyz if i in skips else 0)
                layers.append(nn.Linear(n_in, width))
            self.xyz_layers = nn.ModuleList(layers)
            self.static_sigma = nn.Linear(width, 1)
            self.xyz_encoding_final = nn.Linear(width, width)
            self.dir_encoding = nn.Linear(width + self.in_dir + in_a, width // 2)
            self.static_rgb = nn.Linear(width // 2, 3)
            self.transient = transient
            if transient:
                t_layers, n_in = [], width + in_t
                for _ in range(transient_depth):
                    t_layers += [nn.Linear(n_in, transient_width), nn.ReLU()]
                    n_in = transient_width
                self.transient_encoding = nn.Sequential(*t_layers)
                self.transient_sigma = nn.Linear(transient_width, 1)
                self.transient_rgb = nn.Linear(transient_width, 3)
                self.transient_beta = nn.Linear(transient_width, 1)

    def forward(
        self, xyz_emb: Tensor, dir_emb: Tensor | None, a: Tensor | None, t: Tensor | None, sigma_only: bool = False
    ) -> dict[str, Tensor]:
        """Shape: xyz_emb (P, 63), dir_emb (P, 27), a (P, Ca), t (P, Ct) -> dict of (P,) / (P, 3) outputs."""
        h = xyz_emb
        for i, layer in enumerate(self.xyz_layers):
            if i in self.skips:
                h = torch.cat([xyz_emb, h], dim=-1)
            h = torch.relu(layer(h))
        out = {"sigma": nn.functional.softplus(self.static_sigma(h))[:, 0]}
        if sigma_only:
            return out
        final = self.xyz_encoding_final(h)
        dir_in = [final, dir_emb] + ([a] if a is not None and a.shape[-1] else [])
        out["rgb"] = torch.sigmoid(self.static_rgb(torch.relu(self.dir_encoding(torch.cat(dir_in, -1)))))
        if self.transient:
            t_in = torch.cat([final] + ([t] if t is not None and t.shape[-1] else []), dim=-1)
            ht = self.transient_encoding(t_in)
            out["sigma_t"] = nn.functional.softplus(self.transient_sigma(ht))[:, 0]
            out["rgb_t"] = torch.sigmoid(self.transient_rgb(ht))
            out["beta"] = nn.functional.softplus(self.transient_beta(ht))[:, 0]
        return out


class MlpField(RadianceField):
    """The official NeRF-H: coarse ``NerfW`` (64 stratified samples) + fine ``NerfW`` (64 importance)."""

    hierarchy = "nerf"

    def __init__(
        self,
        appearance: Appearance,
        *,
        width: int = 128,
        n_samples: int = 64,
        n_importance: int = 64,
        netchunk: int = 65536,
    ):
        super().__init__(appearance)
        self.n_samples, self.n_importance, self.netchunk = n_samples, n_importance, netchunk
        self.coarse = NerfW(width=width)
        self.fine = NerfW(width=width, in_a=appearance.static_dim, in_t=appearance.transient_dim, transient=True)

    def _eval(self, net: NerfW, points: Tensor, viewdirs: Tensor, cond: Tensor | None, sigma_only: bool) -> FieldOutput:
        n, s, _ = points.shape
        xyz = positional_encoding(points.reshape(-1, 3), XYZ_FREQS)
        dirs = positional_encoding(viewdirs, DIR_FREQS)[:, None].expand(n, s, -1).reshape(n * s, -1)
        a, t = self.split_cond(cond)
        a = None if a is None else a[:, None].expand(n, s, -1).reshape(n * s, -1)
        t = None if t is None else t[:, None].expand(n, s, -1).reshape(n * s, -1)
        parts = []
        for i in range(0, n * s, self.netchunk):
            sl = slice(i, i + self.netchunk)
            parts.append(
                net(
                    xyz[sl], dirs[sl], None if a is None else a[sl], None if t is None else t[sl], sigma_only=sigma_only
                )
            )
        o = {k: torch.cat([p[k] for p in parts]) for k in parts[0]}
        shape = lambda v: v.reshape(n, s, *v.shape[1:])  # noqa: E731
        return FieldOutput(
            sigma=shape(o["sigma"]),
            rgb=shape(o["rgb"]) if "rgb" in o else None,
            sigma_t=shape(o["sigma_t"]) if "sigma_t" in o else None,
            rgb_t=shape(o["rgb_t"]) if "rgb_t" in o else None,
            beta=shape(o["beta"]) if "beta" in o else None,
        )

    def field_fns(self, coarse_rgb: bool):
        def fine(points, viewdirs, cond):
            return self._eval(self.fine, points, viewdirs, cond, sigma_only=False)

        def coarse(points, viewdirs, cond):
            return self._eval(self.coarse, points, viewdirs, None, sigma_only=not coarse_rgb)

        return fine, coarse
