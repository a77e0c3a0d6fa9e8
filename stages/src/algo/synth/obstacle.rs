//! The obstacle task: over a bar from a start region to a goal region.

use super::{
    GOAL_X, ObstacleParams, SynthDemo, Xoshiro256PlusPlus, intervals, jittered, min_jerk, obstacle_top,
    smooth_noise_2d, taper, uniform,
};

/// Random quantities of one obstacle demo.
#[derive(Debug, Clone)]
pub(super) struct ObstaclePlan {
    pub(super) start: [f64; 2],
    pub(super) goal: [f64; 2],
    pub(super) top: [f64; 2],
    /// Height of the path apex (workspace units), reached above `top`.
    pub(super) apex_y: f64,
    /// Sample intervals of the movement.
    pub(super) n: usize,
    /// Movement duration, seconds.
    pub(super) duration: f64,
    /// Time at which the path is above the bar top, seconds.
    pub(super) apex_time: f64,
}

pub(super) fn plan_obstacle(p: &ObstacleParams, rng: &mut Xoshiro256PlusPlus) -> ObstaclePlan {
    let sj = p.start_jitter;
    let gj = p.goal_jitter;
    let start = [uniform(rng, -sj, sj), uniform(rng, 0.0, sj)];
    let goal = [uniform(rng, GOAL_X - gj, GOAL_X + gj), uniform(rng, 0.0, gj)];
    let top = obstacle_top(p);
    let apex_y = top[1] + p.clearance + uniform(rng, 0.0, p.clearance_jitter);
    let n = intervals(jittered(rng, p.duration_secs, p.duration_jitter), p.sample_rate_hz);
    let duration = n as f64 / p.sample_rate_hz;
    // The x motion is one minimum-jerk move; find the phase where it passes
    // the bar top (s is strictly increasing on (0, 1), so bisection works).
    let target = (top[0] - start[0]) / (goal[0] - start[0]);
    let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
    for _ in 0..64 {
        let mid = 0.5 * (lo + hi);
        if min_jerk(mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    ObstaclePlan { start, goal, top, apex_y, n, duration, apex_time: 0.5 * (lo + hi) * duration }
}

/// Noise-free position at time `t`: x is one minimum-jerk move start → goal;
/// y rises with a minimum-jerk profile to the apex (reached when x is over the
/// bar top) and falls with another to the goal height.
pub(super) fn obstacle_nominal(plan: &ObstaclePlan, t: f64) -> [f64; 2] {
    let x = plan.start[0] + min_jerk(t / plan.duration) * (plan.goal[0] - plan.start[0]);
    let y = if t <= plan.apex_time {
        plan.start[1] + min_jerk(t / plan.apex_time) * (plan.apex_y - plan.start[1])
    } else {
        let tau = (t - plan.apex_time) / (plan.duration - plan.apex_time);
        plan.apex_y + min_jerk(tau) * (plan.goal[1] - plan.apex_y)
    };
    [x, y]
}

pub(super) fn render_obstacle(p: &ObstacleParams, plan: &ObstaclePlan, rng: &mut Xoshiro256PlusPlus) -> SynthDemo {
    let samples = plan.n + 1;
    let (nx, ny) = smooth_noise_2d(rng, samples, p.noise_smoothing_secs, p.sample_rate_hz);
    let mut time_secs = Vec::with_capacity(samples);
    let mut ee = Vec::with_capacity(samples);
    for k in 0..samples {
        let t = k as f64 / p.sample_rate_hz;
        let pt = if k == plan.n {
            plan.goal
        } else {
            let pos = obstacle_nominal(plan, t);
            let a = p.noise * taper(k as f64 / plan.n as f64);
            [pos[0] + a * nx[k], pos[1] + a * ny[k]]
        };
        time_secs.push(t);
        ee.push(pt);
    }
    SynthDemo {
        time_secs,
        ee,
        objects: vec![
            ("goal".to_string(), vec![plan.goal; samples]),
            ("obstacle".to_string(), vec![plan.top; samples]),
        ],
    }
}
