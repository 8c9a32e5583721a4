#!/usr/bin/env python3
"""UOP-Net in PyTorch, layer for layer after trainer/src/model, timed on the shapes of
`uop bench train` / `uop bench infer`, for a side-by-side figure. Optional and never run in CI
(PyTorch CPU is a ~5 GB install: `pip install torch`).

The network is the reference formulation (kNN by one matmul + top-k, edge features
[x_j - x_i, x_i] as a [b, 2c, n, k] tensor, 1x1 convolutions, BatchNorm + LeakyReLU 0.2);
the loss is 10 x cross-entropy + the discriminative loss; Adam. Run it right before or after
`uop bench train` with the same arguments and the same thread count, e.g.

    python3 trainer/bench/torch_reference.py --batch-size 8 --points 2048 --k 40 --steps 2
    target/release/uop bench train --batch-size 8 --points 2048 --k 40 --steps 2

It prints lines in the same shape as uop's ("train step ... mean X s", "inference per cloud
... mean X ms") so the two can be divided.
"""

import argparse
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


def knn(x, k):
    # x [b, c, n] -> [b, n, k] indices of the k nearest (the point itself included)
    inner = -2 * torch.matmul(x.transpose(2, 1), x)
    xx = torch.sum(x**2, dim=1, keepdim=True)
    neg_dist = -xx - inner - xx.transpose(2, 1)
    return neg_dist.topk(k=k, dim=-1)[1]


def edge_features(x, k):
    # x [b, c, n] -> [b, 2c, n, k]: [x_j - x_i, x_i]
    b, c, n = x.shape
    idx = knn(x, k) + torch.arange(b, device=x.device).view(-1, 1, 1) * n
    flat = x.transpose(2, 1).reshape(b * n, c)
    nbr = flat[idx.view(-1)].view(b, n, k, c)
    centre = x.transpose(2, 1).view(b, n, 1, c).expand(-1, -1, k, -1)
    return torch.cat((nbr - centre, centre), dim=3).permute(0, 3, 1, 2).contiguous()


def conv2(i, o):
    return nn.Sequential(nn.Conv2d(i, o, 1, bias=False), nn.BatchNorm2d(o), nn.LeakyReLU(0.2))


def conv1(i, o):
    return nn.Sequential(nn.Conv1d(i, o, 1, bias=False), nn.BatchNorm1d(o), nn.LeakyReLU(0.2))


def fc(i, o):
    return nn.Sequential(nn.Linear(i, o, bias=False), nn.BatchNorm1d(o), nn.LeakyReLU(0.2))


class Transform(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv1, self.conv2 = conv2(6, 64), conv2(64, 128)
        self.conv3 = conv1(128, 1024)
        self.fc1, self.fc2 = fc(1024, 512), fc(512, 256)
        self.out = nn.Linear(256, 9)
        nn.init.zeros_(self.out.weight)
        with torch.no_grad():
            self.out.bias.copy_(torch.eye(3).flatten())

    def forward(self, edges):
        b = edges.shape[0]
        x = self.conv2(self.conv1(edges)).max(dim=-1)[0]
        x = self.conv3(x).max(dim=-1)[0]
        return self.out(self.fc2(self.fc1(x))).view(b, 3, 3)


class UopNet(nn.Module):
    def __init__(self, k=40, shared=1024, emb=32):
        super().__init__()
        self.k = k
        self.transform = Transform()
        self.edge1a, self.edge1b = conv2(6, 64), conv2(64, 64)
        self.edge2a, self.edge2b = conv2(128, 64), conv2(64, 64)
        self.edge3 = conv2(128, 64)
        self.shared = conv1(192, shared)
        self.seg1, self.seg2 = conv1(shared + 192, 512), conv1(512, 256)
        self.sem_hidden, self.sem_out = conv1(256, 128), nn.Conv1d(128, 2, 1)
        self.ins_hidden, self.ins_out = conv1(256, 128), nn.Conv1d(128, emb, 1)

    def forward(self, pts):
        # pts [b, n, 3] -> logits [b, 2, n], embeddings [b, emb, n]
        k = self.k
        x = pts.transpose(2, 1)
        t = self.transform(edge_features(x, k))
        x = torch.bmm(pts, t).transpose(2, 1)
        x1 = self.edge1b(self.edge1a(edge_features(x, k))).max(dim=-1)[0]
        x2 = self.edge2b(self.edge2a(edge_features(x1, k))).max(dim=-1)[0]
        x3 = self.edge3(edge_features(x2, k)).max(dim=-1)[0]
        local = torch.cat((x1, x2, x3), dim=1)
        g = self.shared(local).max(dim=-1, keepdim=True)[0].expand(-1, -1, local.shape[2])
        x = self.seg2(self.seg1(torch.cat((g, local), dim=1)))
        return self.sem_out(self.sem_hidden(x)), self.ins_out(self.ins_hidden(x))


def discriminative(emb, labels, dv=0.5, dd=1.5, gamma=0.001):
    # emb [b, e, n], labels [b, n] (-1 = no instance)
    total = emb.new_zeros(())
    b = emb.shape[0]
    for i in range(b):
        e = emb[i].t()
        ids = [int(v) for v in torch.unique(labels[i]) if v >= 0]
        if not ids:
            continue
        means = torch.stack([e[labels[i] == v].mean(0) for v in ids])
        var = sum(
            (F.relu((e[labels[i] == v] - means[j]).norm(dim=1) - dv) ** 2).mean()
            for j, v in enumerate(ids)
        ) / len(ids)
        c = len(ids)
        dist = e.new_zeros(())
        if c > 1:
            d = (means.unsqueeze(0) - means.unsqueeze(1)).norm(dim=2)
            mask = 1 - torch.eye(c)
            dist = (F.relu(2 * dd - d) ** 2 * mask).sum() / (c * (c - 1))
        reg = means.norm(dim=1).mean()
        total = total + var + dist + gamma * reg
    return total / b


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--points", type=int, default=2048)
    ap.add_argument("--k", type=int, default=40)
    ap.add_argument("--steps", type=int, default=2)
    ap.add_argument("--calls", type=int, default=5)
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    net = UopNet(k=a.k)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-4)
    b, n = a.batch_size, a.points
    pts = torch.rand(b, n, 3) * 2 - 1
    labels = torch.randint(-1, 4, (b, n))
    stable = (labels >= 0).long()

    times = []
    for _ in range(a.steps + 1):
        t = time.perf_counter()
        opt.zero_grad()
        logits, emb = net(pts)
        loss = 10 * F.cross_entropy(logits, stable) + discriminative(emb, labels)
        loss.backward()
        opt.step()
        loss.item()
        times.append(time.perf_counter() - t)
    rest = times[1:]
    print(
        f"torch train step, batch {b} x {n} points, k {a.k}, {a.threads} threads: first "
        f"(warm-up) {times[0]:.3f} s; {len(rest)} steps mean {sum(rest) / len(rest):.3f} s "
        f"(min {min(rest):.3f}, max {max(rest):.3f})"
    )

    net.eval()
    one = torch.rand(1, n, 3) * 0.2 - 0.1
    times = []
    with torch.no_grad():
        for _ in range(a.calls + 1):
            t = time.perf_counter()
            logits, emb = net(one)
            logits.softmax(1).numpy()
            times.append(time.perf_counter() - t)
    rest = times[1:]
    print(
        f"torch inference per cloud (network only, {n} points, k {a.k}, {a.threads} threads): "
        f"mean {1e3 * sum(rest) / len(rest):.1f} ms (min {1e3 * min(rest):.1f}, "
        f"max {1e3 * max(rest):.1f}) over {len(rest)} calls"
    )


if __name__ == "__main__":
    main()
