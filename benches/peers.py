"""Times the Python peers on the workload of `cargo bench --bench learn` (run that first: it writes the data).

    pip install scikit-learn gmr pyswarms
    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python3 benches/peers.py   # one thread, as lfd's stages run at -j 1

Not used by the tests.
"""
import time

import numpy as np

X = np.loadtxt("target/lfd-bench-gmm.csv", delimiter=",", skiprows=1)
assert X.shape == (1400, 3), X.shape


def best_of(f, repeat=20):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    times.sort()
    return times[len(times) // 2]


try:
    from sklearn.mixture import GaussianMixture

    fit = lambda: GaussianMixture(n_components=5, covariance_type="full", random_state=7).fit(X)
    fitted = fit()
    print(
        f"scikit-learn GaussianMixture.fit 1400x3 K=5: {best_of(fit) * 1e3:.2f} ms (median), {fitted.n_iter_} EM iterations, "
        f"log-likelihood per sample {fitted.score(X):.4f}"
    )
    # The data sets of `cargo bench --bench stages` (run that first), with the settings of its `gmm` stages:
    # k-means init, one start, tol 1e-3, 100 iterations, reg 1e-6 (scikit-learn's defaults).
    for name, k in [("mouse", 5), ("nao", 6), ("obstacle", 8)]:
        try:
            D = np.loadtxt(f"target/lfd-bench-gmm-{name}.csv", delimiter=",", skiprows=1)
        except OSError:
            print(f"target/lfd-bench-gmm-{name}.csv missing: run `cargo bench --bench stages` first")
            continue
        lls, iters = [], []
        for seed in range(40):
            g = GaussianMixture(n_components=k, covariance_type="full", random_state=seed).fit(D)
            lls.append(g.score(D))
            iters.append(g.n_iter_)
        f = lambda: GaussianMixture(n_components=k, covariance_type="full", random_state=7).fit(D)
        print(
            f"scikit-learn GaussianMixture.fit {name} {D.shape[0]}x{D.shape[1]} K={k}: {best_of(f, 11) * 1e3:.2f} ms (median), "
            f"EM iterations over seeds 0-39 median {int(np.median(iters))}, log-likelihood per sample over seeds 0-39 "
            f"median {np.median(lls):.4f} worst {min(lls):.4f}"
        )
except ImportError:
    print("scikit-learn not installed")

try:
    from gmr import GMM

    g = GMM(n_components=5, random_state=7)
    g.from_samples(X)
    t = np.linspace(0, 1, 200)[:, None]
    pred = lambda: g.predict(np.array([0]), t)
    print(f"gmr GMM.predict 200 queries K=5: {best_of(pred, 200) * 1e3:.3f} ms (median)")
except ImportError:
    print("gmr not installed")

try:
    import logging

    import pyswarms as ps
    from pyswarms.utils.functions import single_obj as fx

    logging.getLogger("pyswarms").setLevel(logging.ERROR)
    # The workload of experiments/pso-benchmarks.yaml: 10-D, 30 particles x 200 iterations, seeds 0-9, with
    # pyswarms' example constants and its default boundary handling (periodic).
    for name, f, lo, hi in [("rastrigin", fx.rastrigin, -5.12, 5.12), ("rosenbrock", fx.rosenbrock, -5.0, 10.0)]:
        bests, secs = [], []
        for seed in range(10):
            np.random.seed(seed)
            opt = ps.single.GlobalBestPSO(
                n_particles=30, dimensions=10, options={"c1": 0.5, "c2": 0.3, "w": 0.9},
                bounds=(np.full(10, lo), np.full(10, hi)),
            )
            t = time.perf_counter()
            cost, _ = opt.optimize(f, iters=200, verbose=False)
            secs.append(time.perf_counter() - t)
            bests.append(cost)
        bests.sort()
        print(
            f"pyswarms GlobalBestPSO {name}-10D 30x200 seeds 0-9: median best {np.median(bests):.3f}, worst {bests[-1]:.3f}, "
            f"best of all {bests[0]:.3f}; {np.median(secs) / 6000 * 1e6:.2f} us per evaluation (median run {np.median(secs) * 1e3:.1f} ms)"
        )
    # The loop's own cost: an objective that does nothing.
    opt = ps.single.GlobalBestPSO(n_particles=30, dimensions=10, options={"c1": 0.5, "c2": 0.3, "w": 0.9},
                                  bounds=(np.full(10, -1.0), np.full(10, 1.0)))
    t = time.perf_counter()
    opt.optimize(lambda x: np.zeros(x.shape[0]), iters=200, verbose=False)
    print(f"pyswarms loop overhead (objective returns zeros): {(time.perf_counter() - t) / 6000 * 1e6:.2f} us per evaluation")
except ImportError:
    print("pyswarms not installed")
