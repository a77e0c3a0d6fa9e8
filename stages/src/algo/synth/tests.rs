//! Tests of the demo generator: determinism, ranges, clearances, shapes.

use super::motion::smooth_noise;
use super::mouse::MousePlan;
use super::*;

fn track<'a>(demo: &'a SynthDemo, name: &str) -> &'a [[f64; 2]] {
    demo.objects.iter().find(|(n, _)| n == name).map(|(_, t)| t.as_slice()).expect("object present")
}

/// Bit-identical points.
fn same(a: [f64; 2], b: [f64; 2]) -> bool {
    a.map(f64::to_bits) == b.map(f64::to_bits)
}

fn speed(demo: &SynthDemo, k: usize) -> f64 {
    let dt = demo.time_secs[k + 1] - demo.time_secs[k];
    dist(demo.ee[k + 1], demo.ee[k]) / dt
}

/// Mouse plans and demos rebuilt with the same streams as `mouse_demos`.
fn mouse_with_plans(p: &MouseParams, seed: u64) -> Vec<(MousePlan, SynthDemo)> {
    let mut master = Xoshiro256PlusPlus::seed_from_u64(seed);
    (0..p.demos)
        .map(|_| {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(master.random::<u64>());
            let plan = plan_mouse(p, &mut rng);
            let demo = render_mouse(p, &plan, &mut rng);
            (plan, demo)
        })
        .collect()
}

#[test]
fn defaults_are_valid() {
    assert_eq!(MouseParams::default().check(), Ok(()));
    assert_eq!(ObstacleParams::default().check(), Ok(()));
}

#[test]
fn min_jerk_profile_endpoints() {
    assert!(min_jerk(0.0).abs() < 1e-15);
    assert!((min_jerk(1.0) - 1.0).abs() < 1e-15);
    assert!((min_jerk(0.5) - 0.5).abs() < 1e-15);
    assert!(min_jerk(-1.0).abs() < 1e-15 && (min_jerk(2.0) - 1.0).abs() < 1e-15);
}

#[test]
fn smooth_noise_has_roughly_unit_variance() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
    let v = smooth_noise(&mut rng, 20_000, 8.0);
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
    assert!((0.7..1.3).contains(&var), "variance {var}");
    // Low-pass: neighbouring samples are strongly correlated.
    let diff_var = v.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum::<f64>() / v.len() as f64;
    assert!(diff_var < 0.05, "difference variance {diff_var}");
}

#[test]
fn mouse_same_seed_is_bit_identical() {
    let p = MouseParams::default();
    let a = mouse_demos(&p, 42);
    let b = mouse_demos(&p, 42);
    assert_eq!(a.len(), 10);
    assert_eq!(to_csv(&a[3]), to_csv(&b[3]));
    assert_eq!(a, b);
}

#[test]
fn mouse_different_seed_differs() {
    let p = MouseParams::default();
    assert_ne!(mouse_demos(&p, 1), mouse_demos(&p, 2));
}

#[test]
fn obstacle_same_seed_is_bit_identical() {
    let p = ObstacleParams::default();
    let a = obstacle_demos(&p, 42);
    assert_eq!(a.len(), 10);
    assert_eq!(a, obstacle_demos(&p, 42));
}

#[test]
fn obstacle_different_seed_differs() {
    let p = ObstacleParams::default();
    assert_ne!(obstacle_demos(&p, 1), obstacle_demos(&p, 2));
}

#[test]
fn more_demos_keep_earlier_ones() {
    let few = MouseParams { demos: 3, ..MouseParams::default() };
    let many = MouseParams { demos: 8, ..MouseParams::default() };
    assert_eq!(mouse_demos(&few, 9)[..], mouse_demos(&many, 9)[..3]);
}

#[test]
fn demos_within_a_set_differ() {
    let d = mouse_demos(&MouseParams::default(), 5);
    assert_ne!(d[0].ee, d[1].ee);
    let o = obstacle_demos(&ObstacleParams::default(), 5);
    assert_ne!(o[0].ee, o[1].ee);
}

#[test]
fn mouse_object_order_and_lengths() {
    for d in mouse_demos(&MouseParams::default(), 3) {
        let names: Vec<&str> = d.objects.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["bin", "file"]);
        assert_eq!(d.ee.len(), d.time_secs.len());
        for (_, t) in &d.objects {
            assert_eq!(t.len(), d.time_secs.len());
        }
        assert!(d.time_secs[0].abs() < 1e-15);
        assert!(d.time_secs.windows(2).all(|w| (w[1] - w[0] - 0.01).abs() < 1e-9));
    }
}

#[test]
fn mouse_reaches_file_at_grasp_and_ends_at_bin() {
    let p = MouseParams::default();
    for (plan, d) in mouse_with_plans(&p, 11) {
        let file0 = track(&d, "file")[0];
        assert!(dist(d.ee[plan.reach_n], file0) < 0.01);
        let bin = track(&d, "bin")[0];
        assert!(dist(*d.ee.last().expect("samples"), bin) < 0.01);
        // The public demo matches the plan-based reconstruction.
        assert!(dist(file0, plan.file) < 1e-12);
    }
    for d in mouse_demos(&p, 11) {
        let bin = track(&d, "bin")[0];
        assert!(dist(*d.ee.last().expect("samples"), bin) < 0.01);
    }
}

#[test]
fn mouse_pointer_passes_through_file_in_public_output() {
    for d in mouse_demos(&MouseParams::default(), 12) {
        let file0 = track(&d, "file")[0];
        let closest = d.ee.iter().map(|&q| dist(q, file0)).fold(f64::INFINITY, f64::min);
        assert!(closest < 0.01, "closest approach {closest}");
    }
}

#[test]
fn mouse_file_is_static_then_carried() {
    let p = MouseParams::default();
    for (plan, d) in mouse_with_plans(&p, 13) {
        let file = track(&d, "file");
        for (k, (f, e)) in file.iter().zip(&d.ee).enumerate() {
            if k < plan.reach_n {
                assert!(same(*f, plan.file));
            } else {
                assert!(same(*f, *e), "file not carried at sample {k}");
            }
        }
        // It actually travels to the bin.
        let bin = track(&d, "bin");
        assert!(dist(*file.last().expect("samples"), bin[0]) < 0.01);
        assert!(bin.iter().all(|b| same(*b, bin[0])));
    }
}

#[test]
fn mouse_file_and_bin_are_separated() {
    let p = MouseParams::default();
    for d in mouse_demos(&p, 14) {
        let f = track(&d, "file")[0];
        let b = track(&d, "bin")[0];
        assert!(dist(f, b) >= p.min_file_bin_distance);
    }
}

#[test]
fn mouse_velocity_starts_and_ends_near_zero() {
    for d in mouse_demos(&MouseParams::default(), 15) {
        let last = d.ee.len() - 2;
        let peak = (0..=last).map(|k| speed(&d, k)).fold(0.0, f64::max);
        assert!(peak > 0.2, "peak speed {peak}");
        assert!(speed(&d, 0) < 0.02, "start speed {}", speed(&d, 0));
        assert!(speed(&d, last) < 0.02, "end speed {}", speed(&d, last));
    }
}

#[test]
fn mouse_noise_is_small() {
    let p = MouseParams::default();
    let quiet = MouseParams { noise: 0.0, ..p.clone() };
    for ((_, a), (_, b)) in mouse_with_plans(&p, 16).into_iter().zip(mouse_with_plans(&quiet, 16)) {
        let dev = a.ee.iter().zip(&b.ee).map(|(&x, &y)| dist(x, y)).fold(0.0, f64::max);
        assert!(dev > 0.0 && dev < 0.02, "noise deviation {dev}");
    }
}

fn assert_clears(p: &ObstacleParams, seed: u64) {
    let base = [p.obstacle_x, 0.0];
    for d in obstacle_demos(p, seed) {
        let top = track(&d, "obstacle")[0];
        assert!(dist(top, obstacle_top(p)) < 1e-12);
        // Over the top: the sample nearest in x is high enough.
        let k = (0..d.ee.len())
            .min_by(|&i, &j| (d.ee[i][0] - top[0]).abs().total_cmp(&(d.ee[j][0] - top[0]).abs()))
            .expect("samples");
        assert!(d.ee[k][1] > top[1] + 0.8 * p.clearance, "apex {:?} vs top {top:?}", d.ee[k]);
        // Everywhere above the bar: no sample lies under the bar line.
        let (lo, hi) = (base[0].min(top[0]), base[0].max(top[0]));
        for q in &d.ee {
            if q[0] >= lo && q[0] <= hi && hi > lo {
                let frac = (q[0] - base[0]) / (top[0] - base[0]);
                let bar_y = frac * top[1];
                assert!(q[1] > bar_y + 0.01, "sample {q:?} under bar {bar_y}");
            }
        }
    }
}

#[test]
fn obstacle_paths_clear_default_obstacle() {
    assert_clears(&ObstacleParams::default(), 21);
}

#[test]
fn obstacle_paths_clear_obstacle_grid() {
    for &height in &[0.05, 0.2, 0.5, 1.0, 2.0] {
        for &tilt in &[-1.0, -0.6, -0.3, 0.0, 0.3, 0.6, 1.0] {
            let p = ObstacleParams { height, tilt, demos: 5, ..ObstacleParams::default() };
            if p.check().is_ok() {
                assert_clears(&p, 22);
            }
        }
    }
}

#[test]
fn obstacle_starts_near_origin_and_ends_at_goal() {
    let p = ObstacleParams::default();
    for d in obstacle_demos(&p, 23) {
        let names: Vec<&str> = d.objects.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["goal", "obstacle"]);
        assert!(dist(d.ee[0], [0.0, 0.0]) < 0.05);
        let goal = track(&d, "goal")[0];
        assert!(dist(goal, [1.0, 0.0]) < 0.05);
        assert!(dist(*d.ee.last().expect("samples"), goal) < 0.005);
    }
}

#[test]
fn obstacle_velocity_starts_and_ends_near_zero() {
    for d in obstacle_demos(&ObstacleParams::default(), 24) {
        let last = d.ee.len() - 2;
        assert!(speed(&d, 0) < 0.02, "start speed {}", speed(&d, 0));
        assert!(speed(&d, last) < 0.02, "end speed {}", speed(&d, last));
    }
}

#[test]
fn invalid_params_give_no_demos() {
    let m = MouseParams { demos: 0, ..MouseParams::default() };
    assert!(mouse_demos(&m, 1).is_empty());
    let o = ObstacleParams { height: -1.0, ..ObstacleParams::default() };
    assert!(obstacle_demos(&o, 1).is_empty());
}

#[test]
fn set_size_is_bounded() {
    let too_many = MouseParams { demos: MAX_DEMOS + 1, ..MouseParams::default() };
    assert!(too_many.check().unwrap_err().to_string().contains("in 1..=1000"));
    // 1000 demos at 1 kHz for 2.5 s each is 2.5 million samples: over the budget.
    let too_long = MouseParams { demos: 1000, sample_rate_hz: 1000.0, ..MouseParams::default() };
    assert!(too_long.check().unwrap_err().to_string().contains("1000000 samples"), "{:?}", too_long.check());
    assert!(MouseParams { demos: 100, ..MouseParams::default() }.check().is_ok());
    let o = ObstacleParams { demos: 1000, sample_rate_hz: 10_000.0, ..ObstacleParams::default() };
    assert!(o.check().is_err());
}

#[test]
fn error_message_names_field_and_value() {
    let p = ObstacleParams { height: -1.0, ..ObstacleParams::default() };
    let msg = p.check().expect_err("rejected").to_string();
    assert_eq!(msg, "`height` must be in (0, 2], got -1");
}

#[test]
fn csv_header_and_rows() {
    let d = &mouse_demos(&MouseParams::default(), 31)[0];
    let csv = to_csv(d);
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("t,x,y,bin.x,bin.y,file.x,file.y"));
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), d.time_secs.len());
    assert!(rows.iter().all(|r| r.split(',').count() == 7));
    let first: Vec<f64> = rows[0].split(',').map(|v| v.parse().expect("number")).collect();
    assert_eq!(first[1].to_bits(), d.ee[0][0].to_bits());
    assert_eq!(first[4].to_bits(), track(d, "bin")[0][1].to_bits());
    let o = &obstacle_demos(&ObstacleParams::default(), 31)[0];
    let csv = to_csv(o);
    assert!(csv.starts_with("t,x,y,goal.x,goal.y,obstacle.x,obstacle.y\n"));
    assert_eq!(csv.lines().count(), o.time_secs.len() + 1);
}

/// One test per rejected value: `$name`, params type, field, bad value,
/// and the field name the error must report.
macro_rules! rejects {
    ($($name:ident: $ty:ident { $($field:ident).+ = $value:expr } => $reported:expr;)+) => {
        $(
            #[test]
            fn $name() {
                let mut p = $ty::default();
                p.$($field).+ = $value;
                let err = p.check().expect_err("value must be rejected");
                let msg = err.to_string();
                assert!(msg.contains($reported), "{msg}");
            }
        )+
    };
}

rejects! {
    mouse_rejects_zero_demos: MouseParams { demos = 0 } => "`demos`";
    mouse_rejects_zero_rate: MouseParams { sample_rate_hz = 0.0 } => "`sample_rate_hz`";
    mouse_rejects_negative_rate: MouseParams { sample_rate_hz = -100.0 } => "`sample_rate_hz`";
    mouse_rejects_nan_rate: MouseParams { sample_rate_hz = f64::NAN } => "`sample_rate_hz`";
    mouse_rejects_infinite_rate: MouseParams { sample_rate_hz = f64::INFINITY } => "`sample_rate_hz`";
    mouse_rejects_huge_rate: MouseParams { sample_rate_hz = 1e6 } => "`sample_rate_hz`";
    mouse_rejects_negative_noise: MouseParams { noise = -0.001 } => "`noise`";
    mouse_rejects_nan_noise: MouseParams { noise = f64::NAN } => "`noise`";
    mouse_rejects_large_noise: MouseParams { noise = 0.5 } => "`noise`";
    mouse_rejects_zero_smoothing: MouseParams { noise_smoothing_secs = 0.0 } => "`noise_smoothing_secs`";
    mouse_rejects_nan_smoothing: MouseParams { noise_smoothing_secs = f64::NAN } => "`noise_smoothing_secs`";
    mouse_rejects_inverted_file_region: MouseParams { file_region.x_max = 0.1 } => "`file_region.x_max`";
    mouse_rejects_inverted_bin_region_y: MouseParams { bin_region.y_max = -1.0 } => "`bin_region.y_max`";
    mouse_rejects_nan_start_region: MouseParams { start_region.x_min = f64::NAN } => "`start_region.x_min`";
    mouse_rejects_infinite_start_region: MouseParams { start_region.y_max = f64::INFINITY } => "`start_region.y_max`";
    mouse_rejects_negative_min_distance: MouseParams { min_file_bin_distance = -0.1 } => "`min_file_bin_distance`";
    mouse_rejects_unreachable_min_distance: MouseParams { min_file_bin_distance = 5.0 } => "`min_file_bin_distance`";
    mouse_rejects_nan_min_distance: MouseParams { min_file_bin_distance = f64::NAN } => "`min_file_bin_distance`";
    mouse_rejects_zero_reach: MouseParams { reach_secs = 0.0 } => "`reach_secs`";
    mouse_rejects_long_reach: MouseParams { reach_secs = 100.0 } => "`reach_secs`";
    mouse_rejects_negative_dwell: MouseParams { dwell_secs = -0.1 } => "`dwell_secs`";
    mouse_rejects_nan_dwell: MouseParams { dwell_secs = f64::NAN } => "`dwell_secs`";
    mouse_rejects_zero_carry: MouseParams { carry_secs = 0.0 } => "`carry_secs`";
    mouse_rejects_nan_carry: MouseParams { carry_secs = f64::NAN } => "`carry_secs`";
    mouse_rejects_half_jitter: MouseParams { duration_jitter = 0.5 } => "`duration_jitter`";
    mouse_rejects_negative_jitter: MouseParams { duration_jitter = -0.1 } => "`duration_jitter`";
    mouse_rejects_negative_curvature: MouseParams { curvature = -0.1 } => "`curvature`";
    mouse_rejects_large_curvature: MouseParams { curvature = 0.6 } => "`curvature`";

    obstacle_rejects_zero_demos: ObstacleParams { demos = 0 } => "`demos`";
    obstacle_rejects_negative_height: ObstacleParams { height = -1.0 } => "`height`";
    obstacle_rejects_zero_height: ObstacleParams { height = 0.0 } => "`height`";
    obstacle_rejects_tall_height: ObstacleParams { height = 2.5 } => "`height`";
    obstacle_rejects_nan_height: ObstacleParams { height = f64::NAN } => "`height`";
    obstacle_rejects_tilt_at_limit: ObstacleParams { tilt = PI / 3.0 } => "`tilt`";
    obstacle_rejects_negative_tilt_at_limit: ObstacleParams { tilt = -PI / 3.0 } => "`tilt`";
    obstacle_rejects_nan_tilt: ObstacleParams { tilt = f64::NAN } => "`tilt`";
    obstacle_rejects_nan_obstacle_x: ObstacleParams { obstacle_x = f64::NAN } => "`obstacle_x`";
    obstacle_rejects_zero_rate: ObstacleParams { sample_rate_hz = 0.0 } => "`sample_rate_hz`";
    obstacle_rejects_nan_rate: ObstacleParams { sample_rate_hz = f64::NAN } => "`sample_rate_hz`";
    obstacle_rejects_infinite_rate: ObstacleParams { sample_rate_hz = f64::INFINITY } => "`sample_rate_hz`";
    obstacle_rejects_negative_noise: ObstacleParams { noise = -1.0 } => "`noise`";
    obstacle_rejects_nan_noise: ObstacleParams { noise = f64::NAN } => "`noise`";
    obstacle_rejects_noise_above_clearance: ObstacleParams { noise = 0.02 } => "`noise`";
    obstacle_rejects_zero_smoothing: ObstacleParams { noise_smoothing_secs = 0.0 } => "`noise_smoothing_secs`";
    obstacle_rejects_negative_start_jitter: ObstacleParams { start_jitter = -0.01 } => "`start_jitter`";
    obstacle_rejects_large_goal_jitter: ObstacleParams { goal_jitter = 0.2 } => "`goal_jitter`";
    obstacle_rejects_zero_clearance: ObstacleParams { clearance = 0.0 } => "`clearance`";
    obstacle_rejects_nan_clearance: ObstacleParams { clearance = f64::NAN } => "`clearance`";
    obstacle_rejects_negative_clearance_jitter: ObstacleParams { clearance_jitter = -0.1 } => "`clearance_jitter`";
    obstacle_rejects_zero_duration: ObstacleParams { duration_secs = 0.0 } => "`duration_secs`";
    obstacle_rejects_nan_duration: ObstacleParams { duration_secs = f64::NAN } => "`duration_secs`";
    obstacle_rejects_half_jitter: ObstacleParams { duration_jitter = 0.5 } => "`duration_jitter`";
    obstacle_rejects_top_behind_start: ObstacleParams { obstacle_x = -0.5 } => "obstacle top x";
    obstacle_rejects_top_past_goal: ObstacleParams { obstacle_x = 1.2 } => "obstacle top x";
}

#[test]
fn obstacle_rejects_leaning_top_behind_start() {
    let p = ObstacleParams { height: 1.0, tilt: 0.8, ..ObstacleParams::default() };
    assert!(matches!(p.check(), Err(SynthError::Geometry(_))));
}
