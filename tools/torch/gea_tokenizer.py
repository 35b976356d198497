"""GEA's action tokenizer as a PyTorch module, checkpoint-compatible with gea.

Train it on GPUs, save it with save_gea(), load it in C++ with
gea::ActionTokenizer::load(path); load_gea() reads gea's checkpoints back.
Runs with Debian's python3-torch (no other package needed).

    from gea_tokenizer import GeaTokenizer, gea_config
    config = gea_config(embodiments=[embodiment("calvin", 7, min_max(low, high))])
    model = GeaTokenizer(config)               # GEA's sizes: 21 -> 4096 x 3 -> 1024, 2 x 512 codes
    loss, stats = model.loss({"calvin": actions})
    loss.backward(); optimiser.step(); model.ema_update(stats)
    model.save_gea("tokenizer.safetensors")

The state_dict uses gea's tensor names: encoder.layers.{i}.weight [out, in] and
.bias, decoder.layers.{i}.*, rvq.codebooks [Q, K, D], and with EMA codebooks
rvq.ema_counts [Q, K] and rvq.ema_sums [Q, K, D]. The config is gea's JSON
(the metadata key gea.config). The computations follow gea's definitions:
actions normalised per embodiment and zero-padded to padded_dim, greedy
residual VQ (nearest code by squared distance, ties to the lowest index),
straight-through z_q = z + sg(q - z), commitment beta * sum_q mean((sg(e_q) - r_q)^2),
reconstruction MSE averaged over each sample's own dims, EMA codebooks with
Laplace smoothing.

save_gea() also writes gea's self-check (the metadata key gea.self_check, the
layout of gea/tokenizer/io.hpp): for the first 4 embodiments by name, 4 actions
(the normaliser's inverse of 0, -1, +1 and 0.5, -0.5, ... in normalised units),
their token ids and the actions decoded from those ids. gea's load() and
load_gea() verify it, so that weights transposed or misordered between the
frameworks fail at load.
"""
import copy
import json
import os
import sys

import torch

ACTIVATIONS = {
    "identity": lambda x: x,
    "relu": torch.relu,
    "gelu": torch.nn.functional.gelu,
    "gelu_tanh": lambda x: torch.nn.functional.gelu(x, approximate="tanh"),
    "silu": torch.nn.functional.silu,
    "tanh": torch.tanh,
}

SELF_CHECK_EMBODIMENTS = 4
SELF_CHECK_TOLERANCE = 1e-4  # decoded values, relative to max(1, |stored|)
SELF_CHECK_TIE = 1e-4        # squared code distances, relative to the magnitudes compared

# GEA's sizes (gea::TokenizerConfig{}); fields gea chooses where the paper is silent are marked.
DEFAULT_CONFIG = {
    "padded_dim": 21,
    "hidden": 4096,
    "layers": 4,
    "latent": 1024,
    "activation": "relu",  # gea's choice: the paper gives none
    "rvq": {"levels": 2, "codebook_size": 512, "beta": 1.0, "update": "ema", "ema_decay": 0.99,
            "ema_eps": 1e-5, "dead_code_threshold": 0.0, "init": "kmeans", "kmeans_iters": 10},
    "tokens": {"offset": 30000, "layout": "shared"},
    "mse_includes_padding": False,
    "embodiments": [],
}


def none(dim):
    return {"kind": "none", "passthrough": []}


def min_max(low, high, out_of_range="clip", passthrough=()):
    return {"kind": "min_max", "low": [float(v) for v in low], "high": [float(v) for v in high],
            "out_of_range": out_of_range, "passthrough": list(passthrough)}


def mean_std(mean, std, passthrough=()):
    return {"kind": "mean_std", "mean": [float(v) for v in mean], "std": [float(v) for v in std],
            "passthrough": list(passthrough)}


def embodiment(name, dim, normalizer=None):
    return {"name": name, "dim": int(dim), "normalizer": normalizer or none(dim)}


def gea_config(**fields):
    """GEA's config with `fields` replaced (rvq and tokens merge key by key)."""
    c = copy.deepcopy(DEFAULT_CONFIG)
    for k, v in fields.items():
        if k in ("rvq", "tokens"):
            c[k].update(v)
        else:
            c[k] = copy.deepcopy(v)
    return c


class GeaTokenizer(torch.nn.Module):
    def __init__(self, config=None):
        super().__init__()
        self.config = copy.deepcopy(config or DEFAULT_CONFIG)
        c = self.config
        if c["activation"] not in ACTIVATIONS:
            raise ValueError(f"GeaTokenizer: unknown activation {c['activation']!r}")
        widths_e = [c["padded_dim"]] + [c["hidden"]] * (c["layers"] - 1) + [c["latent"]]
        widths_d = [c["latent"]] + [c["hidden"]] * (c["layers"] - 1) + [c["padded_dim"]]
        self.encoder = torch.nn.Module()
        self.decoder = torch.nn.Module()
        # torch.nn.Linear's own initialisation, from the global generator.
        self.encoder.layers = torch.nn.ModuleList(torch.nn.Linear(a, b) for a, b in zip(widths_e, widths_e[1:]))
        self.decoder.layers = torch.nn.ModuleList(torch.nn.Linear(a, b) for a, b in zip(widths_d, widths_d[1:]))
        q, k, d = c["rvq"]["levels"], c["rvq"]["codebook_size"], c["latent"]
        self.rvq = torch.nn.Module()
        self.rvq.register_buffer("codebooks", torch.zeros(q, k, d))
        if c["rvq"]["update"] == "ema":
            # A fresh EMA state (counts 1, sums = codes): what gea assumes after loading codes without one.
            self.rvq.register_buffer("ema_counts", torch.ones(q, k))
            self.rvq.register_buffer("ema_sums", torch.zeros(q, k, d))
        self.embodiments = {e["name"]: e for e in c["embodiments"]}

    # ---- sizes and token ids ------------------------------------------------
    @property
    def levels(self):
        return self.config["rvq"]["levels"]

    @property
    def codebook_size(self):
        return self.config["rvq"]["codebook_size"]

    def codes_to_ids(self, codes):
        t = self.config["tokens"]
        step = self.codebook_size if t["layout"] == "per_level" else 0
        return codes + t["offset"] + step * torch.arange(self.levels, device=codes.device)[None, :]

    def ids_to_codes(self, ids):
        t = self.config["tokens"]
        step = self.codebook_size if t["layout"] == "per_level" else 0
        codes = ids - t["offset"] - step * torch.arange(self.levels, device=ids.device)[None, :]
        if (codes < 0).any() or (codes >= self.codebook_size).any():
            raise ValueError("GeaTokenizer.ids_to_codes: an id is outside the tokenizer's range")
        return codes

    def set_codebooks(self, codebooks, fresh_ema=True):
        """Sets the codes; with EMA, a fresh state (counts 1, sums = codes) unless fresh_ema is False."""
        with torch.no_grad():
            self.rvq.codebooks.copy_(codebooks)
            if fresh_ema and hasattr(self.rvq, "ema_counts"):
                self.rvq.ema_counts.fill_(1.0)
                self.rvq.ema_sums.copy_(self.rvq.codebooks)

    # ---- normalisation ------------------------------------------------------
    def normalize(self, actions, name):
        e = self._embodiment(name, actions)
        n = e["normalizer"]
        x = actions.double()
        if n["kind"] == "min_max":
            lo, hi = self._vec(n["low"], x), self._vec(n["high"], x)
            span = hi - lo
            y = torch.where(span > 0, 2 * (x - lo) / torch.where(span > 0, span, torch.ones_like(span)) - 1,
                            torch.zeros_like(x))
            if n["out_of_range"] == "clip":
                y = y.clamp(-1, 1)
        elif n["kind"] == "mean_std":
            m, s = self._vec(n["mean"], x), self._vec(n["std"], x)
            y = torch.where(s > 0, (x - m) / torch.where(s > 0, s, torch.ones_like(s)), torch.zeros_like(x))
        else:
            y = x
        for j in n.get("passthrough", []):
            y[:, j] = x[:, j]
        return y.to(actions.dtype)

    def denormalize(self, y, name):
        e = self._embodiment(name, y)
        n = e["normalizer"]
        v = y.double()
        if n["kind"] == "min_max":
            lo, hi = self._vec(n["low"], v), self._vec(n["high"], v)
            span = hi - lo
            w = v.clamp(-1, 1) if n["out_of_range"] == "clip" else v
            x = torch.where(span > 0, lo + (w + 1) * 0.5 * span, lo.expand_as(v))
        elif n["kind"] == "mean_std":
            x = self._vec(n["mean"], v) + v * self._vec(n["std"], v)
        else:
            x = v
        for j in n.get("passthrough", []):
            x[:, j] = v[:, j]
        return x.to(y.dtype)

    def pad(self, x):
        out = x.new_zeros(x.shape[0], self.config["padded_dim"])
        out[:, :x.shape[1]] = x
        return out

    # ---- the network --------------------------------------------------------
    def mlp(self, layers, x):
        act = ACTIVATIONS[self.config["activation"]]
        for i, layer in enumerate(layers):
            x = layer(x)
            if i + 1 < len(layers):
                x = act(x)
        return x

    def quantize(self, z):
        """Greedy residual VQ of z [N, D]: codes [N, Q], the sum of codes, and each level's input residual."""
        residual = z.detach()
        codes, residuals = [], []
        total = torch.zeros_like(residual)
        for q in range(self.levels):
            cb = self.rvq.codebooks[q]
            d = (residual[:, None, :] - cb[None, :, :]).pow(2).sum(-1)
            c = d.argmin(dim=1)  # first minimum on ties
            codes.append(c)
            residuals.append(residual)
            total = total + cb[c]
            residual = residual - cb[c]
        return torch.stack(codes, 1), total, residuals

    @torch.no_grad()
    def encode(self, actions, name):
        """Raw actions [N, d] of one embodiment -> token ids [N, Q]."""
        z = self.mlp(self.encoder.layers, self.pad(self.normalize(actions, name)))
        return self.codes_to_ids(self.quantize(z)[0])

    @torch.no_grad()
    def decode(self, ids, name):
        """Token ids [N, Q] -> raw actions [N, d] of one embodiment."""
        codes = self.ids_to_codes(ids)
        z = sum(self.rvq.codebooks[q][codes[:, q]] for q in range(self.levels))
        y = self.mlp(self.decoder.layers, z)[:, :self.embodiments[name]["dim"]]
        return self.denormalize(y, name)

    def loss(self, batch):
        """batch: {embodiment: raw actions [N, d]}, in order. Returns (loss, stats) with
        stats holding the reconstruction MSE, the commitment loss, the codes and
        residuals for ema_update()."""
        xs, dims = [], []
        for name, a in batch.items():
            xs.append(self.pad(self.normalize(a, name)))
            dims += [a.shape[1]] * a.shape[0]
        x = torch.cat(xs)
        dims = torch.tensor(dims, device=x.device)
        z = self.mlp(self.encoder.layers, x)
        codes, quantized, residuals = self.quantize(z)
        beta = self.config["rvq"]["beta"]
        commitment = 0.0
        residual = z
        for q in range(self.levels):
            e = self.rvq.codebooks[q][codes[:, q]]
            commitment = commitment + beta * ((e.detach() - residual) ** 2).mean()
            residual = residual - e
        zq = z + (quantized - z).detach()
        xhat = self.mlp(self.decoder.layers, zq)
        if self.config["mse_includes_padding"]:
            recon = ((xhat - x) ** 2).mean()
        else:
            mask = (torch.arange(x.shape[1], device=x.device)[None, :] < dims[:, None]).to(x.dtype)
            recon = (((xhat - x) ** 2 * mask).sum(1) / dims.to(x.dtype)).mean()
        return recon + commitment, {"reconstruction_mse": recon, "commitment": commitment, "codes": codes,
                                    "residuals": residuals}

    @torch.no_grad()
    def ema_update(self, stats):
        """gea's EMA codebook update from one loss() call's assignments."""
        r = self.config["rvq"]
        g, eps, k = r["ema_decay"], r["ema_eps"], self.codebook_size
        for q in range(self.levels):
            onehot = torch.nn.functional.one_hot(stats["codes"][:, q], k).to(self.rvq.codebooks.dtype)
            self.rvq.ema_counts[q] = g * self.rvq.ema_counts[q] + (1 - g) * onehot.sum(0)
            self.rvq.ema_sums[q] = g * self.rvq.ema_sums[q] + (1 - g) * (onehot.t() @ stats["residuals"][q])
            total = self.rvq.ema_counts[q].sum()
            smoothed = (self.rvq.ema_counts[q] + eps) / (total + k * eps) * total
            self.rvq.codebooks[q] = self.rvq.ema_sums[q] / smoothed[:, None]

    # ---- self-check ---------------------------------------------------------
    def self_check_actions(self, name):
        """The self-check's raw actions of `name`: the normaliser's inverse of the
        centre 0, the corners -1 and +1, and 0.5, -0.5, 0.5, ... (gea's rows)."""
        dim = self.embodiments[name]["dim"]
        u = torch.zeros(4, dim, device=self.rvq.codebooks.device)
        u[1] = -1.0
        u[2] = 1.0
        u[3] = torch.tensor([-0.5 if j % 2 else 0.5 for j in range(dim)])
        return self.denormalize(u, name)

    @torch.no_grad()
    def self_check(self):
        """gea.self_check as a dict, computed by this module; None before the
        codebooks are set (all zero), as gea writes none before they are initialised."""
        if not self.embodiments or not bool(self.rvq.codebooks.any()):
            return None
        out = []
        for name in sorted(self.embodiments)[:SELF_CHECK_EMBODIMENTS]:
            actions = self.self_check_actions(name).float()
            ids = self.encode(actions, name)
            out.append({"name": name, "actions": actions.double().cpu().tolist(), "ids": ids.cpu().tolist(),
                        "decoded": self.decode(ids, name).double().cpu().tolist()})
        return {"version": 1, "embodiments": out}

    @torch.no_grad()
    def verify_self_check(self, check, path="<memory>"):
        """Raises ValueError unless the module reproduces `check` (gea's rule: ids
        exactly except at a tie, decoded values within SELF_CHECK_TOLERANCE)."""
        where = f"GeaTokenizer.load_gea: {path!r}"
        if not isinstance(check, dict) or set(check) != {"version", "embodiments"} or check["version"] != 1:
            raise ValueError(f"{where}: gea.self_check must be {{\"version\": 1, \"embodiments\": [...]}}")
        device = self.rvq.codebooks.device
        for i, e in enumerate(check["embodiments"]):
            if not isinstance(e, dict) or set(e) != {"name", "actions", "ids", "decoded"}:
                raise ValueError(f"{where}: gea.self_check /embodiments/{i} needs name, actions, ids, decoded")
            name = e["name"]
            if name not in self.embodiments:
                raise ValueError(f"{where}: gea.self_check /embodiments/{i}/name: embodiment {name!r} is not "
                                 f"in the config")
            dim = self.embodiments[name]["dim"]
            actions = torch.tensor(e["actions"], dtype=torch.float32, device=device)
            ids = torch.tensor(e["ids"], dtype=torch.long, device=device)
            decoded = torch.tensor(e["decoded"], dtype=torch.float64, device=device)
            n = actions.shape[0]
            if (actions.dim() != 2 or tuple(actions.shape) != (n, dim) or tuple(ids.shape) != (n, self.levels)
                    or tuple(decoded.shape) != (n, dim)):
                raise ValueError(f"{where}: gea.self_check /embodiments/{i}: expected rows of {dim} actions, "
                                 f"{self.levels} ids and {dim} decoded values")

            def fail(row, what):
                raise ValueError(f"{where} self-check failed for embodiment {name!r}, example {row}: {what}; "
                                 f"the weights may be transposed or misordered")

            codes = self.ids_to_codes(ids)
            got = self.encode(actions, name)
            for row in range(n):
                if not torch.equal(got[row], ids[row]):
                    self._check_tie(actions[row:row + 1], name, codes[row], got[row], ids[row], lambda w: fail(row, w))
            out = self.decode(ids, name).double()
            err = ((out - decoded).abs() / decoded.abs().clamp(min=1.0)).amax(dim=1)
            for row in range(n):
                if not float(err[row]) <= SELF_CHECK_TOLERANCE:
                    fail(row, f"decoded action differs by {float(err[row]):g} (tolerance 1e-4)")

    def _check_tie(self, action, name, codes, got, stored, fail):
        # Along the stored codes, each must be as near the residual as the nearest code up to rounding.
        residual = self.mlp(self.encoder.layers, self.pad(self.normalize(action, name)))[0]
        for q in range(self.levels):
            cb = self.rvq.codebooks[q]
            dist = (cb - residual[None, :]).pow(2).sum(-1)
            c = int(codes[q])
            scale = float(residual.pow(2).sum()) + float(cb[c].pow(2).sum())
            if float(dist[c]) - float(dist.min()) > SELF_CHECK_TIE * scale:
                fail(f"token {q} is {int(got[q])}, expected {int(stored[q])} (squared distance "
                     f"{float(dist.min()):g} against {float(dist[c]):g} for the stored code; tie tolerance 1e-4)")
            residual = residual - cb[c]

    # ---- checkpoints --------------------------------------------------------
    def save_gea(self, path, with_ema_state=True):
        """A checkpoint gea::ActionTokenizer::load() reads: gea's names, the config in
        gea.config, the self-check in gea.self_check."""
        state = {k: v.detach().float().cpu().contiguous() for k, v in self.state_dict().items()
                 if with_ema_state or not k.startswith("rvq.ema_")}
        meta = {"gea.config": json.dumps(self.config), "format": "gea.action_tokenizer.v1"}
        check = self.self_check()
        if check is not None:
            meta["gea.self_check"] = json.dumps(check)
        _safetensors().save(path, state, meta)

    @classmethod
    def load_gea(cls, path, verify_self_check=True):
        """Reads a checkpoint gea (or save_gea) wrote; without EMA tensors the EMA state is fresh.
        Its gea.self_check, when present, is verified unless verify_self_check is False."""
        tensors, meta = _safetensors().load(path)
        if "gea.config" not in meta:
            raise ValueError(f"GeaTokenizer.load_gea: {path!r} has no gea.config metadata")
        model = cls(gea_config(**json.loads(meta["gea.config"])))
        state = model.state_dict()
        for name, value in tensors.items():
            if name not in state:
                raise ValueError(f"GeaTokenizer.load_gea: {path!r} holds an unknown tensor {name!r}")
            if tuple(state[name].shape) != tuple(value.shape):
                raise ValueError(f"GeaTokenizer.load_gea: {path!r}: {name!r} is {tuple(value.shape)}, "
                                 f"the config needs {tuple(state[name].shape)}")
        missing = [n for n in state if n not in tensors and not n.startswith("rvq.ema_")]
        if missing:
            raise ValueError(f"GeaTokenizer.load_gea: {path!r} lacks {missing}")
        with torch.no_grad():
            for name, value in tensors.items():
                state[name].copy_(torch.from_numpy(value.copy()))
            if "rvq.ema_counts" not in tensors and hasattr(model.rvq, "ema_counts"):
                model.set_codebooks(model.rvq.codebooks.clone(), fresh_ema=True)
        if verify_self_check and "gea.self_check" in meta:
            try:
                check = json.loads(meta["gea.self_check"])
            except json.JSONDecodeError as e:
                raise ValueError(f"GeaTokenizer.load_gea: {path!r}: gea.self_check is not JSON ({e})") from None
            model.verify_self_check(check, path)
        return model

    # ---- helpers ------------------------------------------------------------
    def _embodiment(self, name, x):
        if name not in self.embodiments:
            raise ValueError(f"GeaTokenizer: unknown embodiment {name!r} (known: {sorted(self.embodiments)})")
        e = self.embodiments[name]
        if x.shape[1] != e["dim"]:
            raise ValueError(f"GeaTokenizer: {name!r} actions must have {e['dim']} columns, got {tuple(x.shape)}")
        return e

    @staticmethod
    def _vec(values, like):
        return torch.tensor(values, dtype=like.dtype, device=like.device)[None, :]


def load_gea(path):
    return GeaTokenizer.load_gea(path)


def _safetensors():
    """The safetensors reader/writer of tools/golden (Debian has no python3-safetensors)."""
    here = os.path.dirname(os.path.abspath(__file__))
    golden = os.path.join(here, "..", "golden")
    if golden not in sys.path:
        sys.path.insert(0, golden)
    import safetensors_io
    return safetensors_io


__all__ = ["GeaTokenizer", "gea_config", "embodiment", "min_max", "mean_std", "none", "load_gea", "DEFAULT_CONFIG"]
