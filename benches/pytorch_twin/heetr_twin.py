"""PyTorch twin of heetr-core's model, for benchmarking only (not a dependency of the product).

Same architecture, sizes and step as `crates/heetr-core` (see its model.rs token layout):
per-camera ResNet-18 (BatchNorm) or small conv trunk -> 1x1 conv keypoints -> spatial softmax ->
Linear -> ReLU; per-modality linear token encoders with placeholders; learned window positions;
input LayerNorm + dropout; pre-LN GPT blocks (ReLU MLP, dropout); action MLP+tanh head at the
proprio token, embedding head at the action token; L_A + L_V^(1) (stop-grad target); AdamW,
warm-up, global-norm clip 0.25. Crops are done on the host in uint8, as in Rust.

Usage: python heetr_twin.py train <paper|small> <batch> <steps>
       python heetr_twin.py infer <paper|small> <steps>
       python heetr_twin.py cache|dedup <paper|small> <batch> <steps> <layout.json>
Prints one JSON object per measurement. cache|dedup are the "encode each frame once" paths of
heetr-train (encode.rs), on the windows `bench_fast_paths layout` prints (see fast_paths below).
"""
import json
import math
import statistics
import sys
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

torch.set_num_threads(2)
torch.set_flush_denormal(True)  # without it timings swing 5x on this CPU (denormals)

PAPER = dict(cams=1, image=84, crop=76, encoder="resnet18", norm="batch", learn_temp=False, kp=32,
             feat=64, proprio=18, action=4, window=30, width=256, heads=4, layers=3, dropout=0.2,
             edrop=0.1)
# ModelConfig::small(): GroupNorm (16 groups), learned spatial-softmax temperature.
SMALL = dict(PAPER, image=72, crop=64, encoder="small", norm="group", learn_temp=True, width=128)


def norm2d(kind, ch):
    return nn.BatchNorm2d(ch) if kind == "batch" else nn.GroupNorm(min(16, ch), ch)


class BasicBlock(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.c1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.n1 = nn.BatchNorm2d(cout)
        self.c2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.n2 = nn.BatchNorm2d(cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))

    def forward(self, x):
        y = F.relu(self.n1(self.c1(x)))
        y = self.n2(self.c2(y))
        return F.relu(y + (x if self.down is None else self.down(x)))


class CameraEncoder(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.log_t = nn.Parameter(torch.zeros(1)) if c["learn_temp"] else None
        if c["encoder"] == "resnet18":
            layers = [nn.Conv2d(3, 64, 7, 2, 3, bias=False), nn.BatchNorm2d(64), nn.ReLU(),
                      nn.MaxPool2d(3, 2, 1)]
            cin = 64
            for i, cout in enumerate([64, 128, 256, 512]):
                for j in range(2):
                    layers.append(BasicBlock(cin, cout, 2 if i > 0 and j == 0 else 1))
                    cin = cout
            cout = 512
        else:
            layers = []
            for cin, cout in [(3, 32), (32, 64), (64, 64)]:
                layers += [nn.Conv2d(cin, cout, 3, 2, 1, bias=False), norm2d(c["norm"], cout), nn.ReLU()]
            cout = 64
        self.trunk = nn.Sequential(*layers)
        self.kp = nn.Conv2d(cout, c["kp"], 1)
        self.fc = nn.Linear(2 * c["kp"], c["feat"])

    def forward(self, x):
        m = self.kp(self.trunk(x))
        if self.log_t is not None:
            m = m * torch.exp(-self.log_t)
        n, k, h, w = m.shape
        p = F.softmax(m.reshape(n, k, h * w), dim=2)
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
        pos = torch.stack([xs.reshape(-1), ys.reshape(-1)], 1)
        return F.relu(self.fc((p @ pos).reshape(n, 2 * k)))


class Block(nn.Module):
    def __init__(self, h, heads, p):
        super().__init__()
        self.ln1, self.ln2 = nn.LayerNorm(h), nn.LayerNorm(h)
        self.qkv, self.proj = nn.Linear(h, 3 * h), nn.Linear(h, h)
        self.fc, self.fc_out = nn.Linear(h, 4 * h), nn.Linear(4 * h, h)
        self.heads, self.p = heads, p
        self.drop = nn.Dropout(p)

    def forward(self, x, mask):
        b, n, h = x.shape
        nh, dh = self.heads, h // self.heads
        q, k, v = self.qkv(self.ln1(x)).reshape(b, n, 3, nh, dh).permute(2, 0, 3, 1, 4)
        s = (q @ k.transpose(2, 3)) / math.sqrt(dh)
        s = s.masked_fill(mask, float("-inf"))
        a = F.dropout(F.softmax(s, -1), self.p, self.training)
        x = x + self.drop(self.proj((a @ v).transpose(1, 2).reshape(b, n, h)))
        return x + self.drop(self.fc_out(F.relu(self.fc(self.ln2(x)))))


class Heetr(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.c = c
        h, nc = c["width"], c["cams"]
        self.encoders = nn.ModuleList([CameraEncoder(c) for _ in range(nc)])
        self.image_tokens = nn.ModuleList([nn.Linear(c["feat"], h) for _ in range(nc)])
        self.proprio_encoder = nn.Linear(c["proprio"], h)
        self.action_encoder = nn.Linear(c["action"], h)
        self.ph_video = nn.Parameter(torch.zeros(nc, h))
        self.ph_proprio = nn.Parameter(torch.zeros(h))
        self.ph_action = nn.Parameter(torch.zeros(h))
        self.ph_goal = nn.Parameter(torch.zeros(h))
        self.goal_proj = nn.Linear(c["feat"] * nc, h)
        self.pos = nn.Embedding(c["window"], h)
        self.ln = nn.LayerNorm(h)
        self.edrop = nn.Dropout(c["edrop"])
        self.blocks = nn.ModuleList([Block(h, c["heads"], c["dropout"]) for _ in range(c["layers"])])
        self.ln_f = nn.LayerNorm(h)
        self.act_hidden, self.act_out = nn.Linear(h, h), nn.Linear(h, c["action"])
        self.embed = nn.Linear(h, c["feat"] * nc)

    def encode(self, goal, frames):
        """goal: per camera [B,3,c,c]; frames: per camera [B*W,3,c,c]. One encoder call per camera."""
        b = goal[0].shape[0]
        gs, fs = [], []
        for enc, g, f in zip(self.encoders, goal, frames):
            out = enc(torch.cat([g, f], 0))
            gs.append(out[:b])
            fs.append(out[b:])
        return torch.cat(gs, 1), torch.cat(fs, 1)

    def forward_features(self, gfeat, ffeat, proprio, action, pad):
        c = self.c
        b, w, h, nc, fd = proprio.shape[0], c["window"], c["width"], c["cams"], c["feat"]
        ffeat = ffeat.reshape(b, w, nc * fd)
        keep = pad.unsqueeze(-1)
        slots = [torch.where(keep, self.image_tokens[i](ffeat[..., i * fd:(i + 1) * fd]), self.ph_video[i])
                 for i in range(nc)]
        slots.append(torch.where(keep, self.proprio_encoder(proprio), self.ph_proprio))
        slots.append(torch.where(keep, self.action_encoder(action), self.ph_action))
        s = nc + 2
        steps = torch.stack(slots, 2) + self.pos.weight[None, :, None, :]
        x = torch.cat([self.goal_proj(gfeat)[:, None], steps.reshape(b, w * s, h)], 1)
        x = self.edrop(self.ln(x))
        n = 1 + w * s
        key_real = torch.cat([torch.ones(b, 1, dtype=torch.bool), pad.repeat_interleave(s, 1)], 1)
        causal = torch.ones(n, n, dtype=torch.bool).triu(1)
        mask = (causal[None] | ~key_real[:, None, :])[:, None]
        for blk in self.blocks:
            x = blk(x, mask)
        y = self.ln_f(x)[:, 1:].reshape(b, w, s, h)
        a = torch.tanh(self.act_out(F.relu(self.act_hidden(y[:, :, nc]))))
        return a, self.embed(y[:, :, nc + 1]), ffeat


def crop(frames_u8, c, train, rng):
    """[n,S,S,3] uint8 -> [n,3,c,c] float in [0,1], random (train) or centred crop."""
    n, s = frames_u8.shape[0], frames_u8.shape[1]
    out = np.empty((n, c, c, 3), np.uint8)
    for i in range(n):
        t, l = (rng.integers(0, s - c + 1, 2) if train else ((s - c) // 2,) * 2)
        out[i] = frames_u8[i, t:t + c, l:l + c]
    return torch.from_numpy(out).permute(0, 3, 1, 2).float().div_(255.0)


def train_bench(c, b, steps):
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    m = Heetr(c).train()
    opt = torch.optim.AdamW(m.parameters(), lr=5e-4, weight_decay=1e-5)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: min((s + 1) / 200, 1))
    w, s = c["window"], c["image"]
    goal = [rng.integers(0, 256, (b, s, s, 3), dtype=np.uint8) for _ in range(c["cams"])]
    frames = [rng.integers(0, 256, (b * w, s, s, 3), dtype=np.uint8) for _ in range(c["cams"])]
    proprio = torch.rand(b, w, c["proprio"]) * 2 - 1
    action = torch.rand(b, w, c["action"]) * 2 - 1
    pad = torch.ones(b, w, dtype=torch.bool)
    times, tf, tb = [], [], []
    for step in range(steps + 1):
        t0 = time.perf_counter()
        g = [crop(x, c["crop"], True, rng) for x in goal]
        f = [crop(x, c["crop"], True, rng) for x in frames]
        gf, ff = m.encode(g, f)
        a, e, tgt = m.forward_features(gf, ff, proprio, action, pad)
        la = ((a - action) ** 2).mean(-1).mean()
        lv = ((e[:, :-1] - tgt[:, 1:].detach()) ** 2).mean(-1).mean()
        loss = la + lv
        t1 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(m.parameters(), 0.25)
        opt.step()
        sched.step()
        t2 = time.perf_counter()
        if step > 0:
            times.append(t2 - t0)
            tf.append(t1 - t0)
            tb.append(t2 - t1)
    med = statistics.median(times)
    return dict(impl="pytorch", torch=torch.__version__, mode="train", batch=b, steps=steps,
                s_per_step=round(med, 4), windows_per_s=round(b / med, 3),
                fwd_s=round(statistics.median(tf), 4), bwd_opt_s=round(statistics.median(tb), 4))


@torch.no_grad()
def infer_bench(c, steps):
    """Per-step eval latency at a full window. cache=False is PLEX's step (re-encode the goal and
    all 30 frames, run the transformer); cache=True encodes only the new frame (as heetr-core's
    Policy). Median over steps after the first."""
    torch.manual_seed(0)
    rng = np.random.default_rng(1)
    m = Heetr(c).eval()
    w, s = c["window"], c["image"]
    img = rng.integers(0, 256, (1, s, s, 3), dtype=np.uint8)
    goal = [crop(img, c["crop"], False, rng) for _ in range(c["cams"])]
    proprio = torch.full((1, w, c["proprio"]), 0.1)
    action = torch.zeros(1, w, c["action"])
    pad = torch.ones(1, w, dtype=torch.bool)
    out = []
    for cache in (True, False):
        feats = None
        gf_cached = None
        times = []
        for _ in range(steps):
            t0 = time.perf_counter()
            if cache:
                new = [crop(img, c["crop"], False, rng) for _ in range(c["cams"])]
                nf = torch.cat([e(x) for e, x in zip(m.encoders, new)], 1)
                feats = nf.repeat(w, 1) if feats is None else torch.cat([feats[1:], nf], 0)
                if gf_cached is None:  # the goal is encoded once per episode, as in Rust
                    gf_cached = torch.cat([e(x) for e, x in zip(m.encoders, goal)], 1)
                m.forward_features(gf_cached, feats, proprio, action, pad)
            else:
                fr = [crop(np.repeat(img, w, 0), c["crop"], False, rng) for _ in range(c["cams"])]
                gf, ff = m.encode(goal, fr)
                m.forward_features(gf, ff, proprio, action, pad)
            times.append(time.perf_counter() - t0)
        out.append(dict(impl="pytorch", mode="infer", cache=cache, steps=steps,
                        ms_per_step=round(1e3 * statistics.median(times[1:]), 2)))
    return out

# ---- "Encode each frame once" (heetr-train encode.rs), for bench_fast_paths' equal-work twin ----
#
# The windows come from `bench_fast_paths layout` (the Rust sampler's batches over its 10 synthetic
# demos): per window its episode, goal episode, and per step the episode step and a real-step mask
# (left padding is not encoded, as in Rust). Pixels are random uint8 (they do not change the work).
#   cache: fine-tuning step as PLEX's (encoders + image tokens and the transformer's input side and
#          blocks but the last frozen); per-window re-encodes every image (train mode, random crops,
#          no gradient), fast gathers embeddings encoded once in eval mode with centre crops.
#   dedup: everything trains; fast encodes each distinct goal and (episode, step) frame once (one
#          random crop each) and gathers the embeddings back to the windows (the gather's backward
#          sums the windows' gradients).


class Plan:
    """The images one side of a step encodes, and where each window slot reads its embedding."""

    def __init__(self, batch, w, distinct):
        rows, self.images = {}, []  # images: ("g", episode) or ("f", episode, step)

        def row(key):
            if not distinct or key not in rows:
                rows[key] = len(self.images)
                self.images.append(key)
            return rows[key]

        self.goal_row = [row(("g", g)) for g in batch["goal_episode"]]
        ep, st, ok = batch["episode"], batch["step"], batch["valid"]
        self.frame_row = [row(("f", ep[r // w], st[r])) if ok[r] else -1 for r in range(len(st))]


def masked_losses(a, e, tgt, action, valid):
    """L_A over real steps + L_V^(1) over real (t, t+1) pairs, stop-grad target (as losses())."""
    am = valid.float()
    la = (((a - action) ** 2).mean(-1) * am).sum() / am.sum().clamp(min=1)
    vm = (valid[:, :-1] & valid[:, 1:]).float()
    lv = (((e[:, :-1] - tgt[:, 1:].detach()) ** 2).mean(-1) * vm).sum() / vm.sum().clamp(min=1)
    return la + lv


def fast_paths(c, bench, b, steps, layout_path):
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    lay = json.load(open(layout_path))
    w, s, nc = c["window"], c["image"], c["cams"]
    assert lay["window"] == w and len(lay["batches"]) >= steps and len(lay["batches"][0]["episode"]) == b
    # Per camera and episode [T, S, S, 3]; the goal image is the episode's last frame.
    eps = [[rng.integers(0, 256, (t, s, s, 3), dtype=np.uint8) for t in lay["lengths"]] for _ in range(nc)]

    def pixels(cam, key):
        return eps[cam][key[1]][-1] if key[0] == "g" else eps[cam][key[1]][key[2]]

    def encode(images, train):  # one encoder call per camera -> [N, nc * F]
        return torch.cat([enc(crop(np.stack([pixels(i, k) for k in images]), c["crop"], train, rng))
                          for i, enc in enumerate(m.encoders)], 1)

    m = Heetr(c).train()
    if bench == "cache":
        frozen = [m.encoders, m.image_tokens, m.goal_proj, m.pos, m.ln, *m.blocks[:-1]]
        for p in nn.ModuleList(frozen).parameters():
            p.requires_grad_(False)
        # The cache: every frame and goal, once, in eval mode with centre crops (chunks of 256).
        t0 = time.perf_counter()
        keys = [("f", e, t) for e, n in enumerate(lay["lengths"]) for t in range(n)]
        keys += [("g", e) for e in range(len(lay["lengths"]))]
        m.encoders.eval()
        with torch.no_grad():
            table = torch.cat([encode(keys[i:i + 256], False) for i in range(0, len(keys), 256)])
        m.encoders.train()
        index = {k: i + 1 for i, k in enumerate(keys)}  # row 0: zeros, for padded steps
        table = torch.cat([torch.zeros(1, table.shape[1]), table]).numpy()
        print(f"cache: {len(keys)} images, {table.nbytes / 2**20:.2f} MiB, built in "
              f"{time.perf_counter() - t0:.1f} s", flush=True)
    trainable = [p for p in m.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(trainable, lr=5e-4, weight_decay=1e-5)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda i: min((i + 1) / 200, 1))
    slow, fast, counts = [], [], {}
    # Warm-up, not timed: one step per side on the first 4 windows of batch 0 (as the Rust bench).
    b0, k = lay["batches"][0], min(4, b)
    warm = dict(episode=b0["episode"][:k], goal_episode=b0["goal_episode"][:k], step=b0["step"][:k * w],
                valid=b0["valid"][:k * w])
    for step, bat in [(None, warm)] + list(enumerate(lay["batches"][:steps])):
        n = len(bat["episode"])
        valid = torch.tensor(bat["valid"]).reshape(n, w)
        proprio = (torch.rand(n, w, c["proprio"]) * 2 - 1) * valid[..., None]
        action = (torch.rand(n, w, c["action"]) * 2 - 1) * valid[..., None]
        plans = {"per-window": Plan(bat, w, False), "fast": Plan(bat, w, True)}
        for side in ("per-window", "fast"):
            p = plans[side]
            t0 = time.perf_counter()
            if side == "fast" and bench == "cache":
                gf = torch.from_numpy(table[[index[("g", g)] for g in bat["goal_episode"]]])
                ff = torch.from_numpy(table[[index[("f", bat["episode"][r // w], t)] if ok else 0
                                             for r, (t, ok) in enumerate(zip(bat["step"], bat["valid"]))]])
                n_enc = 0
            else:
                enc = encode(p.images, True)  # frozen (cache) encoders: no graph is recorded
                padded = torch.cat([torch.zeros(1, enc.shape[1]), enc])
                gf = enc[p.goal_row]
                ff = padded[[r + 1 for r in p.frame_row]]
                n_enc = len(p.images)
            a, e, tgt = m.forward_features(gf, ff, proprio, action, valid)
            loss = masked_losses(a, e, tgt, action, valid)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(trainable, 0.25)
            opt.step()
            sched.step()
            secs = time.perf_counter() - t0
            if step is None:
                print(f"warm-up ({n} windows) {side}: {secs:.3f} s, {n_enc} encoder inputs", flush=True)
                continue
            counts[side] = n_enc
            print(f"step {step} {side}: {secs:.3f} s, {n_enc} encoder inputs, {n / secs:.2f} windows/s",
                  flush=True)
            (fast if side == "fast" else slow).append(secs)
    ms, mf = (sorted(v)[len(v) // 2] for v in (slow, fast))  # the Rust bench's median (upper)
    return dict(impl="pytorch", torch=torch.__version__, bench=bench, batch=b, steps=steps,
                inputs_per_window=counts["per-window"], inputs_fast=counts["fast"],
                per_window_s=round(ms, 3), fast_s=round(mf, 3), speedup=round(ms / mf, 2))


def main():
    mode, model = sys.argv[1], sys.argv[2]
    c = PAPER if model == "paper" else SMALL
    if mode in ("cache", "dedup"):
        r = fast_paths(c, mode, int(sys.argv[3]), int(sys.argv[4]), sys.argv[5])
        r["model"] = model
        print(json.dumps(r))
    elif mode == "train":
        r = train_bench(c, int(sys.argv[3]), int(sys.argv[4]))
        r["model"] = model
        print(json.dumps(r))
    else:
        for r in infer_bench(c, int(sys.argv[3])):
            r["model"] = model
            print(json.dumps(r))


if __name__ == "__main__":
    main()
