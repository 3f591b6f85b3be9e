"""Reference for bench_eval.py: the devkit's RTE/RRE and an SE(3)-aligned ATE of two KITTI pose
files in a few lines of numpy, reading them with np.loadtxt. Usage: ref_eval_loadtxt.py GT EST"""

import sys

import numpy as np


def poses(path):
    rows = np.loadtxt(path, ndmin=2)
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :] = rows.reshape(-1, 3, 4)
    return T


G, E = poses(sys.argv[1]), poses(sys.argv[2])
dist = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(G[:, :3, 3], axis=0), axis=1))])
L = np.arange(100.0, 801.0, 100.0)
first = np.arange(0, len(G), 10)
last = np.searchsorted(dist, dist[first][:, None] + L[None, :], side="right")
ok = last < len(G)
f, l, seg = np.broadcast_to(first[:, None], ok.shape)[ok], last[ok], np.broadcast_to(L, ok.shape)[ok]
inv = np.linalg.inv
X = inv(inv(E[f]) @ E[l]) @ (inv(G[f]) @ G[l])
t_err = np.linalg.norm(X[:, :3, 3], axis=1)
r_err = np.arccos(np.clip(0.5 * (np.trace(X[:, :3, :3], axis1=1, axis2=2) - 1.0), -1.0, 1.0))
p, q = E[:, :3, 3], G[:, :3, 3]  # Umeyama (rigid) of the estimate's positions onto the ground truth's
U, _, Vt = np.linalg.svd((q - q.mean(0)).T @ (p - p.mean(0)))
R = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
e = np.linalg.norm(q - (p - p.mean(0)) @ R.T - q.mean(0), axis=1)
print(
    f"RTE {np.mean(t_err / seg) * 100:.4f} %  RRE {np.degrees(np.mean(r_err / seg)) * 100:.4f} deg/100m  "
    f"ATE SE3 rmse {np.sqrt(np.mean(e * e)):.4f} m"
)
