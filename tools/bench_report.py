#!/usr/bin/python3
"""Writes docs/benchmarks.md (and its plots) from gea_bench's Google Benchmark JSON.

    python3 tools/bench_report.py benchmarks/results.json docs/benchmarks.md

Cases are named <case>/<impl>/<batch> (impl gea, torch, faiss or onednn, and
options such as gea-bf16 and onednn-bf16); the tables
use the _median aggregates of a run with --benchmark_repetitions. The limits
the counters are set against come from the same run: the machine_sgemm GFLOPS
and the machine_read GBps rows. A results file that lacks some cases gives a
report of what is there and a list of what is missing. Standard library only;
the plots need gnuplot and are left out (with a note) without it.
"""
import json
import os
import re
import shutil
import subprocess
import sys

PEERS = ("torch", "faiss")
# oneDNN is a second peer where it applies: its columns stand beside the first
# peer's, each gea implementation's row against oneDNN's of the same option
# (gea -> onednn, gea-bf16 -> onednn-bf16).
ONEDNN = "onednn"

# What oneDNN's cases compare with gea's before timing (they stop, an error row
# in the JSON, when the results disagree).
ONEDNN_CHECKED = {
    "mlp_forward": "outputs within 1e-4 of the largest",
    "mlp_train_step": "parameter and input gradients within 1e-3 of the largest",
    "detokenize": "actions within 1e-4 of the largest (bf16: within 5e-2 of gea's float32 decode)",
    "detokenize_latency": "as detokenize, on the first call",
    "tokenize": "ids on at most 1% of the rows different (count: mismatch_rows)",
}

# Cases whose peer compares its results with gea's before timing and stops
# (an error row in the JSON) when they disagree.
CHECKED = {
    "rvq_encode": "codes identical on every row",
    "rvq_encode_beam8": "codes identical on every row",
    "lora_forward_backward": "outputs without dropout within 1e-4 of the largest",
    "ppo_loss": "loss and gradients within 1e-5 (relative)",
    "gae": "advantages and returns within 1e-5 of the largest",
    "token_head": "log-softmax at the allowed ids and the taken log-probs within 1e-5 of the largest, "
                  "-inf elsewhere",
    "token_head_grad": "logits' gradient within 1e-5 of the largest",
    "token_pool": "pooled tokens within 1e-5 of the largest",
}

# What each case measures, in the order the report lists them.
CASES = {
    "machine_sgemm": "the machine's single-precision GEMM rate (the GFLOPS limit below)",
    "machine_read": "the machine's memory read bandwidth (the GBps limit below)",
    "mlp_forward": "an MLP forward pass (batch: rows)",
    "mlp_train_step": "an MLP training step: forward, backward, optimiser (batch: rows)",
    "linear_parts": "one 4096 x 4096 Linear + ReLU split into its parts, ms (gea: layer, GEMM, weight and input packing, bias + ReLU; oneDNN: fused inner product)",
    "tokenize": "action tokenization (batch: actions)",
    "detokenize": "action detokenization (batch: actions)",
    "detokenize_latency": "detokenization latency, p50, p99 and p99.9 of 10,000 single calls (batch: actions)",
    "detokenize_table": "detokenization through a lookup table (batch: actions)",
    "train_step": "a tokenizer training step (batch: rows)",
    "rvq_encode": "greedy residual-VQ encode, 2 levels x 512 codes x 1024 dims; gea and FAISS codes "
                  "compared in setup, the case stops if any row differs (batch: vectors)",
    "rvq_encode_beam8": "residual-VQ encode by beam search of width 8 (FAISS: ResidualQuantizer with "
                        "max_beam_size = 8); codes compared as for rvq_encode (batch: vectors)",
    "rvq_decode": "residual-VQ decode: the sum of each vector's codes (batch: vectors)",
    "rvq_train_step": "residual-VQ training step: forward, backward, EMA codebook update (batch: vectors)",
    "lora_forward_backward": "LoRA r = 128 on a 4096 x 4096 Linear, forward + backward (batch: rows)",
    "ppo_loss": "clipped PPO loss and its gradient to the token log-probs, 2 tokens per step "
                "(batch: tokens)",
    "gae": "GAE over a 1024 x 1024 (T x E) rollout; torch: a loop over T of vector ops over E "
           "(batch: T x E)",
    "token_head": "masked log-softmax over a 152,064-id vocabulary with 512 allowed ids and the taken "
                  "ids' log-probs; torch: masked_fill, log_softmax, gather (batch: rows)",
    "token_head_grad": "log-softmax, log-prob, entropy and their gradient over a 512-id action slice "
                       "(batch: rows)",
    "token_pool": "bilinear pooling of 27 x 27 x 1152 visual tokens to 14 x 14; torch: LLaVA-OneVision's "
                  "get_2dPool (batch: frames)",
    "mean_pool": "mean of each frame's 196 visual tokens (batch: frames)",
    "preprocess_bilinear": "preprocessing of a 1080 x 1920 screen to 384 x 384, bilinear",
    "preprocess_bicubic": "preprocessing of a 1080 x 1920 screen to 384 x 384, bicubic",
    "preprocess_area": "preprocessing of a 1080 x 1920 screen to 384 x 384, area",
    "sequence_build": "one training example's token sequence (batch: steps of context)",
    "mixture_sample": "one draw from the training mixture",
}

NAME = re.compile(r"^(?P<case>[^/]+)/(?P<impl>(?:gea|onednn)(?:-[a-z0-9-]+)?|torch|faiss)/(?P<batch>\d+)(?:/.*)?$")
TO_NS = {"ns": 1.0, "us": 1e3, "ms": 1e6, "s": 1e9}


def fmt_time(ns):
    if ns is None:
        return ""
    for unit, scale in (("s", 1e9), ("ms", 1e6), ("us", 1e3)):
        if ns >= scale:
            return "%.3g %s" % (ns / scale, unit)
    return "%.3g ns" % ns


def fmt_num(x, digits=3):
    return "" if x is None else "%.*g" % (digits, x) if abs(x) < 10 ** digits else "%.0f" % x


def load(path):
    """(context, {case: {impl: {batch: row}}}, errors) from the JSON at path."""
    with open(path) as f:
        data = json.load(f)
    cases, errors = {}, []
    for b in data.get("benchmarks", []):
        m = NAME.match(b.get("run_name", b.get("name", "")))
        if not m:
            continue
        key = (m["case"], m["impl"], int(m["batch"]))
        if b.get("error_occurred"):
            errors.append((key, b.get("error_message", "")))
            continue
        # The median of the repetitions, or the single run of a run without them.
        if b.get("run_type") == "aggregate" and b.get("aggregate_name") != "median":
            continue
        slot = cases.setdefault(key[0], {}).setdefault(key[1], {})
        if b.get("run_type") == "aggregate" or key[2] not in slot:
            slot[key[2]] = b
    ctx = dict(data.get("context", {}))
    ctx["repetitions"] = max((b.get("repetitions", 1) for b in data.get("benchmarks", [])), default=None)
    return ctx, cases, errors


def real_ns(row):
    return row["real_time"] * TO_NS.get(row.get("time_unit", "ns"), 1.0)


def time_cell(row):
    """Wall-clock median, with the benchmark thread's CPU time per iteration beside it."""
    if row is None:
        return "-"
    cpu = row["cpu_time"] * TO_NS.get(row.get("time_unit", "ns"), 1.0)
    return "%s (cpu %s)" % (fmt_time(real_ns(row)), fmt_time(cpu))


def cpuinfo():
    """(model name, physical cores, cache size) from /proc/cpuinfo, None where absent."""
    info = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                k, _, v = line.partition(":")
                info.setdefault(k.strip(), v.strip())
    except OSError:
        pass
    return info.get("model name"), info.get("cpu cores"), info.get("cache size")


def header_define(path, names):
    """The values of the #defines `names` in a header, None when it is absent."""
    try:
        with open(path) as f:
            text = f.read()
    except OSError:
        return None
    values = []
    for n in names:
        m = re.search(r"#define\s+%s\s+(\d+)" % n, text)
        if not m:
            return None
        values.append(m.group(1))
    return ".".join(values)


def limits(cases):
    """(peak GFLOPS, read GBps) from the machine_* rows, None where absent."""
    def best(case, counter):
        values = [r.get(counter) for impls in [cases.get(case, {})] for rows in impls.values()
                  for r in rows.values() if r.get(counter)]
        return max(values) if values else None
    return best("machine_sgemm", "GFLOPS"), best("machine_read", "GBps")


def fraction(row, peak_gflops, read_gbps):
    if row is None:
        return ""
    if row.get("GFLOPS") and peak_gflops:
        return "%.0f%% of GEMM peak" % (100.0 * row["GFLOPS"] / peak_gflops)
    if row.get("GBps") and read_gbps:
        return "%.0f%% of read BW" % (100.0 * row["GBps"] / read_gbps)
    return ""


def counters(row):
    if row is None:
        return ""
    parts = []
    for name, unit in (("GFLOPS", " GFLOPS"), ("GBps", " GB/s"), ("p50_us", " us p50"), ("p99_us", " us p99"),
                       ("p999_us", " us p99.9"), ("p99_over_p50", " p99/p50"), ("ns_per_action", " ns/action"), ("rel_err", " rel. difference"),
                       ("ids_changed", " ids changed"), ("rows_changed", " rows changed"),
                       ("total_ms", " ms layer"), ("gemm_ms", " ms GEMM"), ("pack_rhs_ms", " ms weight packing"),
                       ("pack_input_ms", " ms input packing"), ("bias_relu_ms", " ms bias + ReLU"),
                       ("prepacked_gemm_ms", " ms GEMM on a weight packed once"),
                       ("forward_ms", " ms forward"), ("rvq_ms", " ms RVQ"), ("backward_ms", " ms backward"),
                       ("optimiser_ms", " ms optimiser"), ("bound_ms", " ms bound"), ("over_bound", "x the bound")):
        if row.get(name) is not None:
            parts.append(fmt_num(row[name]) + unit)
    return ", ".join(parts)


def onednn_twin(impl):
    """oneDNN's implementation that a gea implementation's row is set against."""
    # gea-bf16-act (bfloat16 activations too) is set against oneDNN's bf16,
    # which rounds its activations as well.
    if impl and impl.endswith("-act"):
        impl = impl[:-len("-act")]
    return ONEDNN + impl[len("gea"):] if impl else ONEDNN


def case_table(case, impls, peak, bw):
    """One row per batch and gea implementation (gea and its options, such as
    gea-bf16), each against the case's peer and, where it has the case,
    oneDNN's implementation of the same option."""
    peer = next((p for p in PEERS if p in impls), None)
    geas = sorted((i for i in impls if i == "gea" or i.startswith("gea-")), key=lambda i: (i != "gea", i))
    other = impls.get(peer, {}) if peer else {}
    onednns = [i for i in impls if i == ONEDNN or i.startswith(ONEDNN + "-")]
    out = []
    head = ["batch"]
    if len(geas) > 1:
        head.append("gea impl")
    head.append("gea median")
    if peer:
        head += [peer + " median", "ratio (%s / gea)" % peer]
    if onednns:
        head += ["onednn median", "ratio (onednn / gea)"]
    head += ["gea counters", "gea vs limit"]
    if peer:
        head += [peer + " counters", peer + " vs limit"]
    if onednns:
        head += ["onednn counters", "onednn kernels"]
    out.append("| " + " | ".join(head) + " |")
    out.append("|" + "---|" * len(head))
    batches = set(other)
    for impl in geas + onednns:
        batches |= set(impls[impl])
    for batch in sorted(batches):
        p = other.get(batch)
        for n, impl in enumerate(geas or [None]):
            g = impls.get(impl, {}).get(batch) if impl else None
            if g is None and n > 0:
                continue
            cells = [str(batch)]
            if len(geas) > 1:
                cells.append(impl)
            cells.append(time_cell(g))
            if peer:
                ratio = "%.2f" % (real_ns(p) / real_ns(g)) if g and p else ""
                cells += [time_cell(p) if n == 0 else "", ratio]
            o = impls.get(onednn_twin(impl), {}).get(batch) if onednns else None
            if onednns:
                label = onednn_twin(impl) + ": " if o and impl and impl != "gea" else ""
                cells += [label + time_cell(o) if o else "", "%.2f" % (real_ns(o) / real_ns(g)) if g and o else ""]
            cells += [counters(g), fraction(g, peak, bw)]
            if peer:
                cells += [counters(p) if n == 0 else "", fraction(p, peak, bw) if n == 0 else ""]
            if onednns:
                cells += [(counters(o) + (", " if counters(o) else "") + fraction(o, peak, bw)).strip(", ") if o else "",
                          "`%s`" % o["label"] if o and o.get("label") else ""]
            out.append("| " + " | ".join(cells) + " |")
    return out


def gnuplot_terminal():
    """The first PNG terminal this gnuplot has, or None."""
    exe = shutil.which("gnuplot")
    if not exe:
        return None
    try:
        listing = subprocess.run([exe, "-e", "set terminal"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    text = listing.stdout + listing.stderr
    for term in ("pngcairo", "png"):
        if re.search(r"^\s*%s\s" % term, text, re.M):
            return term
    return None


def plot(term, png, title, ylabel, series):
    """series: [(label, [(batch, y)])]; True when the PNG was written."""
    series = [(label, pts) for label, pts in series if pts]
    if not series:
        return False
    data_dir = os.path.dirname(png)
    data_files, plots = [], []
    for i, (label, pts) in enumerate(series):
        path = "%s.%d.dat" % (png, i)
        with open(path, "w") as f:
            for x, y in sorted(pts):
                f.write("%d %.9g\n" % (x, y))
        data_files.append(path)
        plots.append("'%s' using 1:2 with linespoints title '%s'" % (path, label))
    script = "\n".join([
        "set terminal %s size 800,500" % term,
        "set output '%s'" % png,
        "set title '%s'" % title,
        "set xlabel 'batch size'",
        "set ylabel '%s'" % ylabel,
        "set logscale xy",
        "set grid",
        "set key left top",
        "plot " + ", ".join(plots),
    ])
    try:
        subprocess.run(["gnuplot"], input=script, text=True, check=True, capture_output=True, timeout=60)
        ok = os.path.exists(png)
    except (OSError, subprocess.SubprocessError):
        ok = False
    for path in data_files:
        os.remove(path)
    return ok and os.path.isdir(data_dir)


def plots(cases, md_path):
    """Markdown lines for the detokenize and tokenize plots."""
    term = gnuplot_terminal()
    wanted = [
        ("detokenize", "detokenize_time.png", "detokenize: time per call", "median time per call (us)",
         lambda r: real_ns(r) / 1e3),
        ("tokenize", "tokenize_throughput.png", "tokenize: throughput", "actions per second",
         lambda r: r.get("items_per_second")),
    ]
    lines = []
    plot_dir = os.path.join(os.path.dirname(md_path) or ".", "benchmarks")
    for case, name, title, ylabel, value in wanted:
        impls = cases.get(case)
        if not impls:
            lines.append("- %s: no results in this run, no plot." % case)
            continue
        if term is None:
            lines.append("- %s: gnuplot with a PNG terminal not found, no plot." % case)
            continue
        os.makedirs(plot_dir, exist_ok=True)
        png = os.path.join(plot_dir, name)
        series = [(impl, [(b, value(r)) for b, r in sorted(rows.items()) if value(r)])
                  for impl, rows in sorted(impls.items())]
        if plot(term, png, title, ylabel, series):
            lines.append("![%s](benchmarks/%s)" % (title, name))
        else:
            lines.append("- %s: gnuplot failed, no plot." % case)
    return lines


# GEA's action decoder {1024, 4096, 4096, 4096, 21}: its float32 weight and
# bias bytes, all read once by a batch-1 decode (the first layer's are not
# when it is precomputed on the codes).
DECODER = [1024, 4096, 4096, 4096, 21]
DECODER_BYTES = 4 * sum(DECODER[i] * DECODER[i + 1] + DECODER[i + 1] for i in range(len(DECODER) - 1))


def row(cases, case, impl, batch):
    return cases.get(case, {}).get(impl, {}).get(batch)


def targets(cases, bw, compile_ratios=None):
    """The targets gea is held to, each against this run's figures."""
    out = ["## Targets", "",
           "Each of gea's performance targets against this run (ratio: peer time / gea time).", "",
           "| target | measured | met |", "|---|---|---|"]

    def line(target, measured, ok):
        out.append("| %s | %s | %s |" % (target, measured, "-" if ok is None else ("yes" if ok else "no")))

    def ratio(case, batch, peer, impl="gea"):
        g, p = row(cases, case, impl, batch), row(cases, case, peer, batch)
        return real_ns(p) / real_ns(g) if g and p else None

    def against(target, case, batch, peer, need, impl="gea"):
        r = ratio(case, batch, peer, impl)
        line(target, "%.2fx" % r if r else "not in this run", None if r is None else r >= need)

    d1 = row(cases, "detokenize", "gea", 1)
    if d1 and bw:
        bound_ns = DECODER_BYTES / (bw * 1e9) * 1e9
        x = real_ns(d1) / bound_ns
        line("`detokenize/gea/1` within 1.1x of the bandwidth bound (%.1f MB / %s GB/s = %s)"
             % (DECODER_BYTES / 1e6, fmt_num(bw), fmt_time(bound_ns)), "%s, %.2fx the bound" % (fmt_time(real_ns(d1)), x),
             x <= 1.1)
    else:
        line("`detokenize/gea/1` within 1.1x of the bandwidth bound", "not in this run", None)
    against("`detokenize/gea-bf16/1` at least 3x libtorch", "detokenize", 1, "torch", 3.0, "gea-bf16")
    # The latency mode (an InferenceExecutor) is held to the tail target; its
    # p50 is set against the default mode's, which is listed without a target.
    # The pinned-worker rows are the executor's other mode, listed without a target.
    for mode, default in (("gea-latency", "gea"), ("gea-first-layer-latency", "gea-first-layer"),
                          ("gea-bf16-latency", "gea-bf16"), ("gea-pinned-latency", "gea"),
                          ("gea-bf16-pinned-latency", "gea-bf16")):
        lat, base = row(cases, "detokenize_latency", mode, 1), row(cases, "detokenize_latency", default, 1)
        pinned = "pinned" in mode
        if pinned and not lat:
            continue
        target = ("`detokenize_latency/%s/1` (one pinned worker): p99 over p50" % mode if pinned
                  else "`detokenize_latency/%s/1`: p99 within 1.5x of p50" % mode)
        if lat and lat.get("p99_over_p50"):
            cost = ""
            if base and base.get("p50_us"):
                cost = "; p50 %.2fx the default mode's (p50 %s us, p99 %s us, %.2fx)" % (
                    lat["p50_us"] / base["p50_us"], fmt_num(base["p50_us"]), fmt_num(base["p99_us"]),
                    base["p99_over_p50"])
            line(target, "p50 %s us, p99 %s us, p99.9 %s us (%.2fx)%s"
                 % (fmt_num(lat["p50_us"]), fmt_num(lat["p99_us"]), fmt_num(lat.get("p999_us")),
                    lat["p99_over_p50"], cost), None if pinned else lat["p99_over_p50"] <= 1.5)
        else:
            line(target, "not in this run", None)
    tab = [r for r in (row(cases, "detokenize_table", "gea", b) for b in (1, 256)) if r and r.get("ns_per_action")]
    if tab:
        worst = max(r["ns_per_action"] for r in tab)
        line("`detokenize_table`: under 1 us per action", "%s ns per action at most" % fmt_num(worst), worst < 1000)
    else:
        line("`detokenize_table`: under 1 us per action", "not in this run", None)
    against("`tokenize/gea/4096` at least 1.05x libtorch", "tokenize", 4096, "torch", 1.05)
    bf = row(cases, "tokenize", "gea-bf16", 4096)
    r = ratio("tokenize", 4096, "torch", "gea-bf16")
    changed = ""
    if bf and bf.get("ids_changed") is not None:
        changed = "; %d of %d ids (%d of 4096 rows) differ from float32's" % (
            bf["ids_changed"], 2 * 4096, bf.get("rows_changed", 0))
    line("`tokenize/gea-bf16/4096` at least 1.5x libtorch's float32", ("%.2fx" % r if r else "not in this run")
         + changed, None if r is None else r >= 1.5)
    against("`train_step/gea/256` at least 1.2x libtorch", "train_step", 256, "torch", 1.2)
    ts = row(cases, "train_step", "gea", 256)
    bound_target = ("`train_step/gea/256` within 1.3x of its bound (the forward and backward products at the SGEMM "
                    "rate plus one AdamW pass at the read bandwidth, both measured by the case)")
    if ts and ts.get("bound_ms"):
        x = real_ns(ts) / (ts["bound_ms"] * 1e6)
        parts = ", ".join("%s %s ms" % (p, fmt_num(ts[p + "_ms"])) for p in ("forward", "rvq", "backward", "optimiser", "other")
                          if (p + "_ms") in ts)
        line(bound_target, "%s against %s (products %s ms + AdamW %s ms), %.2fx; %s"
             % (fmt_time(real_ns(ts)), fmt_time(ts["bound_ms"] * 1e6), fmt_num(ts.get("gemm_bound_ms")),
                fmt_num(ts.get("adamw_bound_ms")), x, parts), x <= 1.3)
    else:
        line(bound_target, "not in this run", None)
    against("`rvq_encode/gea/4096` at least 2x FAISS, identical codes", "rvq_encode", 4096, "faiss", 2.0)
    against("`rvq_encode_beam8/gea/4096` at least 2x FAISS, identical codes", "rvq_encode_beam8", 4096, "faiss", 2.0)
    against("`ppo_loss/gea/1048576` at least 1x libtorch", "ppo_loss", 1048576, "torch", 1.0)
    against("`gae/gea/1048576` at least 1x libtorch", "gae", 1048576, "torch", 1.0)
    against("`token_head/gea/64` at least 1x libtorch", "token_head", 64, "torch", 1.0)
    for b in (32, 256):
        against("`mlp_forward/gea/%d` at least 1x libtorch" % b, "mlp_forward", b, "torch", 1.0)
    # Parity with oneDNN where it applies.
    for case, batches, impl in (("mlp_forward", (1, 32, 256), "gea"), ("detokenize", (1, 32, 256), "gea"),
                                ("detokenize", (1, 32, 256), "gea-bf16-act"), ("tokenize", (4096,), "gea"),
                                ("mlp_train_step", (256,), "gea")):
        for b in batches:
            against("`%s/%s/%d` at least 1x oneDNN (`%s`)" % (case, impl, b, onednn_twin(impl)), case, b,
                    onednn_twin(impl), 1.0, impl)
    rvq = (compile_ratios or {}).get("rvq")
    line("compile time of a unit with `<gea/rvq.hpp>` that encodes within 1.5x of `<Eigen/Core>` alone",
         "%.2fx (tools/compile_time.sh, below)" % rvq if rvq else "not in this run", None if rvq is None else rvq <= 1.5)
    out.append("")
    return out


# Why a peer is ahead of gea where it is, from this suite's measurements
# (docs text; keyed by (case, peer impl)); a row without an entry says so.
# Measured in the 2026-12-25 run (benchmarks/results.json); linear_parts splits
# one 4096 x 4096 layer into its parts.
_KERNEL = ("oneDNN's JIT brgemm kernel (weights packed once into 16 x 64 blocks) runs one 4096 x 4096 layer at "
           "379 GFLOPS against Eigen's GEBP kernel under gea at 264-292 (linear_parts/onednn/256 22.6 ms, "
           "linear_parts/gea/256 32.5 ms; machine_sgemm 292 GFLOPS): gea also repacks each weight per call "
           "(2.9 ms of the 32.5), but with the weight packed once its product still takes 29.5 ms, so most of "
           "the gap is the microkernel's rate (both use AVX-512 FMAs)")
_PACKING = ("at this batch the per-call packing of the weights dominates: Eigen's GEBP repacks each 4096 x 4096 "
            "weight on every call, 2.8 ms of a 6.6 ms layer at batch 32 (linear_parts/gea/32), where oneDNN "
            "reads weights it packed once (2.9 ms for the layer); packed once, gea's layer would take 4.6 ms, the "
            "rest the microkernel's rate (367 against about 230 GFLOPS)")
_BF16 = ("both multiply bfloat16 pairs with vdpbf16ps; oneDNN's brgemm reads weights it packed once into "
         "blocks (719 GFLOPS at batch 256), gea-bf16-act's kernel reads row-major bfloat16 weights without "
         "panel packing and is bound by its loads from L2 (485 GFLOPS, 1.4x gea-bf16's 340, where the "
         "instruction allows 2x)")
WHY = {
    ("mlp_forward", "onednn", 32): _PACKING,
    ("mlp_forward", "onednn", 256): _KERNEL,
    ("linear_parts", "onednn", 32): _PACKING,
    ("linear_parts", "onednn", 256): _KERNEL,
    ("detokenize", "onednn", 32): _PACKING,
    ("detokenize", "onednn", 256): _KERNEL,
    ("tokenize", "onednn", 4096): _KERNEL + "; the residual search is gea's on both sides",
    ("mlp_train_step", "onednn", 256): ("oneDNN's training primitives (x64:gemm:jit on plain weights, 304 GFLOPS "
                                        "overall) run above Eigen's GEBP rate (machine_sgemm 292 GFLOPS); gea's "
                                        "step is its products at Eigen's rate plus its element-wise passes"),
    ("detokenize", "onednn-bf16", 32): _BF16,
    ("detokenize", "onednn-bf16", 256): _BF16,
    ("detokenize_latency", "onednn-bf16", 1): ("gea-bf16 keeps its activations in float32 and widens every "
                                              "bfloat16 weight before its FMA (65 GB/s of weights at p50); "
                                              "oneDNN's bf16 rounds the activations too and runs vdpbf16ps "
                                              "(79 GB/s), as gea-bf16-act does: detokenize/gea-bf16-act/1 is "
                                              "level with it (1.01x)"),
}


def who_is_ahead(cases):
    """Every case with a peer: for each batch, gea's fastest implementation of
    the peer's precision against each peer implementation."""
    out = ["## Who is ahead", "",
           "For every case measured against a peer: the peer's time over gea's (above 1: gea is ahead), "
           "gea's float32 implementations against a float32 peer and gea's bf16 ones against a bf16 peer "
           "(`-bf16` in the name); where the peer is ahead, why.", "",
           "| case | batch | gea impl | peer | ratio | ahead | why, where gea is not ahead |",
           "|---|---|---|---|---|---|---|"]
    order = [c for c in CASES if c in cases] + sorted(c for c in cases if c not in CASES)
    for case in order:
        impls = cases[case]
        peers = [i for i in impls if not (i == "gea" or i.startswith("gea-"))]
        if not peers or case.startswith("machine_"):
            continue
        for peer in sorted(peers, key=lambda p: (p.split("-")[0] == ONEDNN, p)):
            bf16 = peer.endswith("-bf16")
            for batch in sorted(impls[peer]):
                best = None
                for g in impls:
                    if not (g == "gea" or g.startswith("gea-")) or ("bf16" in g) != bf16:
                        continue
                    r = impls[g].get(batch)
                    if r and (best is None or real_ns(r) < real_ns(best[1])):
                        best = (g, r)
                if best is None:
                    continue
                ratio = real_ns(impls[peer][batch]) / real_ns(best[1])
                ahead = "gea, %.2fx" % ratio if ratio >= 1 else "%s, %.2fx" % (peer, 1 / ratio)
                why = "" if ratio >= 1 else WHY.get((case, peer, batch), WHY.get((case, peer), "not yet explained"))
                out.append("| %s | %d | %s | %s | %.2f | %s | %s |" % (case, batch, best[0], peer, ratio, ahead, why))
    out.append("")
    return out


def compile_times(results):
    """The compile-time table benchmarks/run wrote beside the results
    (tools/compile_time.sh), as (markdown lines, {unit: x Eigen/Core})."""
    path = os.path.join(os.path.dirname(os.path.abspath(results)), "compile_time.md")
    try:
        with open(path) as f:
            table = [l.rstrip("\n") for l in f if l.startswith("|")]
    except OSError:
        return [], {}
    ratios = {}
    for l in table[2:]:
        cells = [c.strip() for c in l.strip("|").split("|")]
        try:
            ratios[cells[0]] = float(cells[-1])
        except (ValueError, IndexError):
            pass
    return table, ratios


def torch_blas(config):
    m = re.search(r"BLAS_INFO=([^,\s]+)", config or "")
    return m.group(1) if m else None


def main(argv):
    if len(argv) != 3:
        sys.stderr.write("usage: bench_report.py RESULTS.json OUT.md\n")
        return 2
    results, md_path = argv[1], argv[2]
    ctx, cases, errors = load(results)
    peak, bw = limits(cases)
    model, cores, cache_size = cpuinfo()
    libblas = os.path.realpath("/usr/lib/x86_64-linux-gnu/libblas.so.3")
    faiss = header_define("/usr/include/faiss/Index.h",
                          ["FAISS_VERSION_MAJOR", "FAISS_VERSION_MINOR", "FAISS_VERSION_PATCH"])
    eigen = header_define("/usr/include/eigen3/Eigen/src/Core/util/Macros.h",
                          ["EIGEN_WORLD_VERSION", "EIGEN_MAJOR_VERSION", "EIGEN_MINOR_VERSION"])

    md = ["# gea benchmarks", "",
          "Generated by `tools/bench_report.py` from `%s` (written by `benchmarks/run`)." % results,
          "Each case is `<case>/<impl>/<batch>`; times are the median of %s repetitions of wall-clock time,"
          % (ctx.get("repetitions") or "the"),
          "every implementation at %s threads. Beside each is the CPU time of the thread that ran the case "
          "(Google Benchmark's cpu_time; work on other threads is not in it)."
          % ctx.get("threads", "?"),
          "Ratio is peer wall-clock time / gea wall-clock time (above 1: gea took less time).", ""]
    for key, when in sorted(ctx.items()):
        if key.endswith("_rerun"):
            md += ["The `%s` rows were measured on %s, after the main run (new rows, or a change to that case's "
                   "code), and put in the results file; every other row is from the main run (its date is under "
                   "Machine)." % (key[:-len("_rerun")], when), ""]
    md += ["## Machine", ""]
    md.append("- CPU: %s (%s logical CPUs%s, %s MHz per CPU as Google Benchmark read it)"
              % (model or "unknown", ctx.get("num_cpus", "?"),
                 ", %s physical cores" % cores if cores else "", fmt_num(ctx.get("mhz_per_cpu"), 4)))
    caches = ctx.get("caches", [])
    if caches:
        md.append("- Caches: " + "; ".join(
            "L%d %s %d KiB (shared by %d)" % (c["level"], c["type"].lower(), c["size"] // 1024, c["num_sharing"])
            for c in caches))
    elif cache_size:
        md.append("- Caches: none in the JSON context; /proc/cpuinfo gives a cache size of %s" % cache_size)
    if ctx.get("load_avg"):
        md.append("- Load average at the start of the run: " + ", ".join("%.2f" % x for x in ctx["load_avg"]))
    md.append("- Run on %s, Google Benchmark library built as %s" % (ctx.get("date", "?"),
                                                                    ctx.get("library_build_type", "?")))
    md += ["", "## Libraries", ""]
    md.append("- Eigen %s (headers at /usr/include/eigen3)" % (eigen or "3.4"))
    md.append("- %s" % ctx.get("torch", "libtorch: not in this run"))
    md.append("- FAISS %s (headers at /usr/include/faiss)" % faiss if faiss else "- FAISS: version unknown")
    md.append("- OpenBLAS: %s" % ctx.get("openblas", "not reported"))
    md.append("- %s" % ctx.get("onednn", "oneDNN: not in this run"))
    md += ["", "Which BLAS each side used:", ""]
    md.append("- gea: %s" % ctx.get("gea_gemm", "not reported"))
    tb = torch_blas(ctx.get("torch_config"))
    if tb:
        md.append("- libtorch: BLAS_INFO=%s in its build configuration%s" %
                  (tb, "; its BLAS calls go to libblas.so.3, here %s" % libblas if tb == "generic" else ""))
    md.append("- FAISS: libblas.so.3, here %s" % libblas)
    if "onednn" in ctx:
        md.append("- oneDNN: its own JIT kernels (no BLAS); the kernels each case used are in its table's "
                  "onednn kernels column, as `DNNL_VERBOSE=1` names them")
    md.append("")

    if peak or bw:
        md.append("Limits from this run: GEMM peak %s GFLOPS (machine_sgemm), read bandwidth %s GB/s "
                  "(machine_read)." % (fmt_num(peak) or "not measured", fmt_num(bw) or "not measured"))
    else:
        md.append("This run has no machine_sgemm or machine_read rows: no fractions of the limits.")
    md.append("")

    compile_table, compile_ratios = compile_times(results)
    md += targets(cases, bw, compile_ratios)
    md += who_is_ahead(cases)
    if compile_table:
        md += ["## Compile time", "",
               "CPU seconds (user + sys) of `g++ -std=c++17 -O2 -c` on translation units that each include one "
               "gea header and use it once, against `<Eigen/Core>` alone; the median of 5 compiles, measured by "
               "`tools/compile_time.sh` after the cases of this run (docs/compile_time.md says what each unit "
               "pays for).", ""] + compile_table + [""]
    md += ["## Results", ""]
    order = [c for c in CASES if c in cases] + sorted(c for c in cases if c not in CASES)
    for case in order:
        md += ["### %s" % case, ""]
        if case in CASES:
            md += [CASES[case][0].upper() + CASES[case][1:] + ".", ""]
        md += case_table(case, cases[case], peak, bw) + [""]

    md += ["## Agreement checks", "",
           "Before timing, these cases compare the peer's results with gea's on the same inputs and stop "
           "with an error when they differ:", ""]
    stopped = {e[0][0] for e in errors}
    for case, what in CHECKED.items():
        if case in stopped:
            state = "stopped in this run (below)"
        elif case in cases and any(p in cases[case] for p in PEERS):
            state = "passed in this run"
        else:
            state = "not in this run"
        md.append("- `%s`: %s; %s" % (case, what, state))
    md.append("")
    if any(ONEDNN in impls or ONEDNN + "-bf16" in impls for impls in cases.values()):
        md += ["oneDNN's cases compare with gea's on the same weights and inputs in the same way:", ""]
        for case, what in ONEDNN_CHECKED.items():
            if any(e[0][0] == case and e[0][1].startswith(ONEDNN) for e in errors):
                state = "stopped in this run (below)"
            elif any(i.startswith(ONEDNN) for i in cases.get(case, {})):
                state = "passed in this run"
            else:
                state = "not in this run"
            md.append("- `%s`: %s; %s" % (case, what, state))
        md.append("")
    if errors:
        md += ["## Cases that stopped", ""]
        for (case, impl, batch), msg in errors:
            md.append("- `%s/%s/%d`: %s" % (case, impl, batch, msg))
        md.append("")
    missing = [c for c in CASES if c not in cases and not any(e[0][0] == c for e in errors)]
    if missing:
        md += ["## Not in this run", "", ", ".join("`%s`" % c for c in missing), ""]

    md += ["## Plots", ""] + plots(cases, md_path) + [""]
    md += ["## Data-parallel training", "",
           "The all-reduce cost per step of the GEA-size tokenizer (302.8 MB of gradients), the step time at 1 "
           "and 2 processes and the scaling across hosts over a stated network are measured by "
           "`gea_bench_mpi`, a separate program run under mpirun; its figures are in "
           "[distributed.md](distributed.md#cost).", ""]
    os.makedirs(os.path.dirname(md_path) or ".", exist_ok=True)
    with open(md_path, "w") as f:
        f.write("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
