"""Times the Python peers on the workload of `cargo bench --bench learn` (run that first: it writes the data).

    pip install scikit-learn gmr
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
