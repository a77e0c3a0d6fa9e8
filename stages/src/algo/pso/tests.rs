//! Tests of the swarm: convergence on closed-form minima, bounds under every strategy, each stopping rule, the
//! update against its formula, and resuming from serialized state.

use super::*;

fn run(f: impl Fn(&[f64]) -> f64, mut swarm: Swarm, stop: &Stop) -> (Swarm, StopReason) {
    loop {
        let values: Vec<f64> = swarm.x.iter().map(|x| f(x)).collect();
        if let Some(r) = swarm.observe(&values, stop) {
            return (swarm, r);
        }
    }
}

fn budget(n: usize) -> Stop {
    Stop { max_evaluations: n, patience: None, tol: 0.0, target: None }
}

fn box_of(dims: usize, lo: f64, hi: f64) -> (Vec<f64>, Vec<f64>) {
    (vec![lo; dims], vec![hi; dims])
}

#[test]
fn spso_defaults_reach_1e_minus_8_on_the_sphere() {
    for seed in 0..5 {
        let (lo, hi) = box_of(10, -5.12, 5.12);
        let swarm = Swarm::new(Settings::default(), lo, hi, None, seed);
        let stop = Stop { target: Some(1e-8), ..budget(30 * 1000) };
        let (swarm, reason) = run(|x| Benchmark::Sphere.eval(x), swarm, &stop);
        assert_eq!(reason, StopReason::Target, "seed {seed}: best {}", swarm.best().1);
        assert!(swarm.best().1 <= 1e-8);
        assert!(swarm.best().0.iter().all(|v| v.abs() < 1e-3));
    }
}

#[test]
fn benchmarks_are_zero_at_their_minimizers_and_positive_elsewhere() {
    for b in [Benchmark::Sphere, Benchmark::Rastrigin, Benchmark::Rosenbrock, Benchmark::Ackley] {
        let at = b.eval(&b.minimizer(7));
        assert!(at.abs() < 1e-12, "{b:?}: {at}");
        assert!(b.eval(&[0.3, -0.7, 1.9]) > 0.1, "{b:?}");
    }
    // Hand-computed values.
    assert!((Benchmark::Rastrigin.eval(&[1.0]) - 1.0).abs() < 1e-12);
    assert!((Benchmark::Rastrigin.eval(&[0.5]) - (10.0 + 0.25 + 10.0)).abs() < 1e-12);
    assert!((Benchmark::Rosenbrock.eval(&[0.0, 0.0]) - 1.0).abs() < 1e-12);
    assert!((Benchmark::Rosenbrock.eval(&[-1.0, 1.0]) - 4.0).abs() < 1e-12);
}

#[test]
fn every_boundary_strategy_keeps_particles_in_the_box() {
    // The minimum (0) lies outside the box [1, 2]^4, so the swarm presses against the lower walls.
    for boundary in [
        Boundary::ClampReflect,
        Boundary::Clamp,
        Boundary::ClampStop,
        Boundary::Reflect,
        Boundary::Periodic,
        Boundary::Random,
    ] {
        for clamp in [None, Some(0.2)] {
            let settings = Settings { particles: 12, boundary, velocity_clamp: clamp, ..Settings::default() };
            let (lo, hi) = box_of(4, 1.0, 2.0);
            let mut swarm = Swarm::new(settings, lo, hi, Some(&[5.0, -5.0, 1.5, 1.5]), 3);
            assert_eq!(swarm.x[0], [2.0, 1.0, 1.5, 1.5], "the start is clamped into the box");
            for _ in 0..60 {
                for x in &swarm.x {
                    assert!(x.iter().all(|v| (1.0..=2.0).contains(v)), "{boundary:?}: {x:?}");
                }
                let values: Vec<f64> = swarm.x.iter().map(|x| Benchmark::Sphere.eval(x)).collect();
                if swarm.observe(&values, &budget(12 * 1000)).is_some() {
                    break;
                }
            }
            let best = swarm.best().1;
            // Mirroring, wrapping and random re-draws never leave a particle on the wall: they get near it only.
            let tol = match boundary {
                Boundary::Periodic | Boundary::Random => 1.5,
                Boundary::Reflect => 0.05,
                _ => 1e-6,
            };
            assert!(best - 4.0 < tol, "{boundary:?} {clamp:?}: best {best}");
            if let Some(f) = clamp {
                assert!(swarm.v.iter().flatten().all(|v| v.abs() <= f * 1.0 + 1e-12));
            }
        }
    }
    assert!((reflect(2.3, 1.0, 2.0) - 1.7).abs() < 1e-12 && (reflect(0.8, 1.0, 2.0) - 1.2).abs() < 1e-12);
    assert!((reflect(3.5, 1.0, 2.0) - 1.5).abs() < 1e-12);
    assert!((wrap(2.25, 1.0, 2.0) - 1.25).abs() < 1e-12 && (wrap(0.75, 1.0, 2.0) - 1.75).abs() < 1e-12);
}

#[test]
fn each_stopping_rule_stops() {
    let (lo, hi) = box_of(3, -1.0, 1.0);
    let settings = Settings { particles: 5, ..Settings::default() };
    // Budget: whole iterations only, 23 evaluations allow 4 iterations of 5.
    let (s, r) =
        run(|x| Benchmark::Sphere.eval(x), Swarm::new(settings.clone(), lo.clone(), hi.clone(), None, 1), &budget(23));
    assert_eq!((r, s.trace.len()), (StopReason::Budget, 4));
    // Stall: a constant function never improves after iteration 0, so it stops after `patience` more.
    let stop = Stop { patience: Some(7), tol: 1e-12, ..budget(10_000) };
    let (s, r) = run(|_| 1.0, Swarm::new(settings.clone(), lo.clone(), hi.clone(), None, 1), &stop);
    assert_eq!((r, s.trace.len()), (StopReason::Stall, 8));
    // Target.
    let stop = Stop { target: Some(0.5), ..budget(10_000) };
    let (s, r) =
        run(|x| Benchmark::Sphere.eval(x), Swarm::new(settings.clone(), lo.clone(), hi.clone(), None, 1), &stop);
    assert_eq!(r, StopReason::Target);
    assert!(s.best().1 <= 0.5 && s.trace[s.trace.len() - 2].best > 0.5);
    // The trace's best never rises (a best is kept), and failures never become a best.
    let (s, _) = run(
        |x| if x[0] > 0.0 { f64::NAN } else { Benchmark::Sphere.eval(x) },
        Swarm::new(settings, lo, hi, None, 2),
        &budget(500),
    );
    assert!(s.trace.windows(2).all(|w| w[1].best <= w[0].best));
    assert!(s.best().0[0] <= 0.0 && s.trace.iter().map(|t| t.failed).sum::<usize>() > 0);
}

#[test]
fn one_step_follows_the_update_formula() {
    // Without attraction (c1 = c2 = 0) a particle moves by w·v; with w = 0 as well it does not move at all.
    let (lo, hi) = box_of(2, -100.0, 100.0);
    let settings = Settings { particles: 3, inertia: 0.5, cognitive: 0.0, social: 0.0, ..Settings::default() };
    let mut s = Swarm::new(settings, lo.clone(), hi.clone(), None, 9);
    let (x0, v0) = (s.x.clone(), s.v.clone());
    s.observe(&[1.0, 2.0, 3.0], &budget(100));
    for i in 0..3 {
        for d in 0..2 {
            let want = (x0[i][d] + 0.5 * v0[i][d]).clamp(-100.0, 100.0);
            assert!((s.x[i][d] - want).abs() < 1e-12);
        }
    }
    // With one particle at its own best, the guide terms vanish whatever r1 and r2 are.
    let settings = Settings { particles: 1, inertia: 0.0, ..Settings::default() };
    let mut s = Swarm::new(settings, lo, hi, Some(&[3.0, 4.0]), 9);
    s.observe(&[0.0], &budget(100));
    assert_eq!(s.x[0], [3.0, 4.0]);
}

#[test]
fn same_seed_same_swarm_and_a_resumed_state_continues_exactly() {
    let (lo, hi) = box_of(6, -5.12, 5.12);
    let settings = Settings { particles: 8, topology: Topology::Ring, ..Settings::default() };
    let f = |x: &[f64]| Benchmark::Rastrigin.eval(x);
    let (a, _) = run(f, Swarm::new(settings.clone(), lo.clone(), hi.clone(), None, 11), &budget(8 * 50));
    let (b, _) = run(f, Swarm::new(settings.clone(), lo.clone(), hi.clone(), None, 11), &budget(8 * 50));
    assert_eq!(a.trace, b.trace);
    assert_eq!(a.best().0, b.best().0);
    let (c, _) = run(f, Swarm::new(settings.clone(), lo.clone(), hi.clone(), None, 12), &budget(8 * 50));
    assert_ne!(a.trace, c.trace);
    // Stop after 20 iterations, serialize, deserialize, go on: the same as never stopping.
    let mut s = Swarm::new(settings, lo, hi, None, 11);
    for _ in 0..20 {
        let values: Vec<f64> = s.x.iter().map(|x| f(x)).collect();
        s.observe(&values, &budget(8 * 50));
    }
    let bytes = serde_json::to_vec(&s).unwrap();
    let resumed: Swarm = serde_json::from_slice(&bytes).unwrap();
    let (d, _) = run(f, resumed, &budget(8 * 50));
    assert_eq!(a.trace, d.trace);
    assert_eq!(a.best().0, d.best().0);
}
