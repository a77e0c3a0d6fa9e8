//! The mouse task: start → file → bin, with placement, timing and rendering of one demo.

use super::{
    MAX_PLACEMENT_ATTEMPTS, MouseParams, Rect, SynthDemo, Xoshiro256PlusPlus, curved_segment, dist, intervals,
    jittered, random_sign, smooth_noise_2d, taper, uniform, uniform_in,
};

/// Random quantities of one mouse demo; times are in sample intervals.
#[derive(Debug, Clone)]
pub(super) struct MousePlan {
    pub(super) start: [f64; 2],
    pub(super) file: [f64; 2],
    pub(super) bin: [f64; 2],
    /// Intervals of the reach; the grasp happens at sample `reach_n`.
    pub(super) reach_n: usize,
    pub(super) dwell_n: usize,
    pub(super) carry_n: usize,
    /// Lateral bump amplitudes (workspace units) of reach and carry.
    pub(super) reach_bump: f64,
    pub(super) carry_bump: f64,
}

impl MousePlan {
    pub(super) fn total_samples(&self) -> usize {
        self.reach_n + self.dwell_n + self.carry_n + 1
    }
}

pub(super) fn plan_mouse(p: &MouseParams, rng: &mut Xoshiro256PlusPlus) -> MousePlan {
    let start = uniform_in(rng, &p.start_region);
    let (file, bin) = place_file_and_bin(p, rng);
    let rate = p.sample_rate_hz;
    let reach_n = intervals(jittered(rng, p.reach_secs, p.duration_jitter), rate);
    let dwell = jittered(rng, p.dwell_secs, p.duration_jitter);
    let dwell_n = (dwell * rate).round() as usize;
    let carry_n = intervals(jittered(rng, p.carry_secs, p.duration_jitter), rate);
    let reach_bump = random_sign(rng) * uniform(rng, 0.0, p.curvature) * dist(start, file);
    let carry_bump = random_sign(rng) * uniform(rng, 0.0, p.curvature) * dist(file, bin);
    MousePlan { start, file, bin, reach_n, dwell_n, carry_n, reach_bump, carry_bump }
}

/// Draws file and bin until they are at least `min_file_bin_distance` apart;
/// after `MAX_PLACEMENT_ATTEMPTS` keeps the best-separated pair seen.
pub(super) fn place_file_and_bin(p: &MouseParams, rng: &mut Xoshiro256PlusPlus) -> ([f64; 2], [f64; 2]) {
    let mut best = (p.file_region_center(), p.bin_region_center());
    let mut best_d = f64::NEG_INFINITY;
    for _ in 0..MAX_PLACEMENT_ATTEMPTS {
        let file = uniform_in(rng, &p.file_region);
        let bin = uniform_in(rng, &p.bin_region);
        let d = dist(file, bin);
        if d >= p.min_file_bin_distance {
            return (file, bin);
        }
        if d > best_d {
            best_d = d;
            best = (file, bin);
        }
    }
    best
}

impl MouseParams {
    pub(super) fn file_region_center(&self) -> [f64; 2] {
        rect_center(&self.file_region)
    }
    pub(super) fn bin_region_center(&self) -> [f64; 2] {
        rect_center(&self.bin_region)
    }
}

pub(super) fn rect_center(r: &Rect) -> [f64; 2] {
    [0.5 * (r.x_min + r.x_max), 0.5 * (r.y_min + r.y_max)]
}

/// Noise-free pointer position and noise weight at sample `k`.
pub(super) fn mouse_nominal(plan: &MousePlan, k: usize) -> ([f64; 2], f64) {
    let carry_from = plan.reach_n + plan.dwell_n;
    if k <= plan.reach_n {
        let tau = k as f64 / plan.reach_n as f64;
        let pos = curved_segment(plan.start, plan.file, plan.reach_bump, tau);
        (pos, taper(tau))
    } else if k <= carry_from {
        (plan.file, 0.0)
    } else {
        let tau = (k - carry_from) as f64 / plan.carry_n as f64;
        let pos = curved_segment(plan.file, plan.bin, plan.carry_bump, tau);
        (pos, taper(tau))
    }
}

pub(super) fn render_mouse(p: &MouseParams, plan: &MousePlan, rng: &mut Xoshiro256PlusPlus) -> SynthDemo {
    let n = plan.total_samples();
    let (nx, ny) = smooth_noise_2d(rng, n, p.noise_smoothing_secs, p.sample_rate_hz);
    let mut time_secs = Vec::with_capacity(n);
    let mut ee = Vec::with_capacity(n);
    let mut file = Vec::with_capacity(n);
    for k in 0..n {
        let (pos, w) = mouse_nominal(plan, k);
        let a = p.noise * w;
        let pt = [pos[0] + a * nx[k], pos[1] + a * ny[k]];
        time_secs.push(k as f64 / p.sample_rate_hz);
        ee.push(pt);
        file.push(if k < plan.reach_n { plan.file } else { pt });
    }
    SynthDemo { time_secs, ee, objects: vec![("bin".to_string(), vec![plan.bin; n]), ("file".to_string(), file)] }
}
