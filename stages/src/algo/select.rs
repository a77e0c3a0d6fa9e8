//! Choosing the number of components of a GMM per frame: fit every candidate K on all demos, score it by BIC or by
//! leave-one-demo-out likelihood, keep the best. Pure: the fits are independent jobs that the caller may run in
//! parallel ([`Env::map`]); seeds come from the caller per job label, so the result does not depend on how the
//! jobs were scheduled.
//!
//! On trajectory data samples are strongly correlated in time, so BIC over demos × steps samples keeps rewarding
//! more components; held-out demos measure what generalizes (the default of the `gmm` stage).

use crate::algo::gmm::{FitReport, GmmError, GmmFitParams, GmmModel, fit_gmm, log_likelihood};
use crate::types::Rows;
use nalgebra::DMatrix;

/// How the kept K is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Criterion {
    /// Best mean held-out log-likelihood per sample, each demo left out once.
    HeldOut,
    /// Lowest BIC of the fit on all demos.
    Bic,
}

/// One fit: a frame, a number of components, and the demo left out (`None`: all demos).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FitJob {
    pub frame: usize,
    pub k: usize,
    pub left_out: Option<usize>,
}

impl FitJob {
    /// The label of the job's random stream: distinct for every (frame, K, fold).
    pub fn label(&self) -> String {
        match self.left_out {
            None => format!("frame {}/K {}/all demos", self.frame, self.k),
            Some(d) => format!("frame {}/K {}/without demo {d}", self.frame, self.k),
        }
    }
}

/// What one job gave.
#[derive(Clone, Debug)]
pub enum JobResult {
    /// The fit on all demos.
    All(Box<(GmmModel, FitReport)>),
    /// Mean log-likelihood per sample of the left-out demo.
    HeldOut(f64),
}

/// A failed fit, with the frame and K it belongs to.
#[derive(Clone, Debug, PartialEq)]
pub struct SelectError {
    pub frame: usize,
    pub k: usize,
    pub error: GmmError,
}

/// What the caller provides: seeds, a (possibly parallel) map over jobs, progress and cancellation.
pub trait Env: Sync {
    /// The seed of a job (ignored by deterministic initializations).
    fn seed(&self, job: &FitJob) -> u64;
    /// Runs `f` on every job; results in job order.
    fn map(
        &self,
        jobs: &[FitJob],
        f: &(dyn Fn(&FitJob) -> Option<Result<JobResult, SelectError>> + Sync),
    ) -> Vec<Option<Result<JobResult, SelectError>>>;
    /// One more job finished, of `total`.
    fn finished(&self, done: usize, total: usize);
    fn cancelled(&self) -> bool;
}

/// One frame's data: the (t, y…) samples of each demo.
pub struct FrameData<'a> {
    pub time: &'a [f64],
    /// Per demo, per sample: the constraint (without time).
    pub demos: &'a [Rows],
}

/// Scores of one candidate K.
#[derive(Clone, Debug, PartialEq)]
pub struct Scored {
    pub k: usize,
    pub report: FitReport,
    pub held_out_ll: Option<f64>,
}

/// One frame's selection: every candidate's scores and the kept model (the fit of the best K on all demos).
#[derive(Clone, Debug)]
pub struct Selected {
    pub candidates: Vec<Scored>,
    pub model: GmmModel,
    pub fit: FitReport,
}

/// Why a selection stopped.
#[derive(Clone, Debug, PartialEq)]
pub enum Stop {
    Fit(SelectError),
    Cancelled,
}

/// Selects K for every frame. `fit_params(k)` gives the EM settings of a K. With one candidate nothing is scored
/// held-out; with [`Criterion::HeldOut`] every frame needs at least 2 demos (the caller checks).
pub fn select(
    frames: &[FrameData<'_>],
    ks: &[usize],
    criterion: Criterion,
    fit_params: &(dyn Fn(usize) -> GmmFitParams + Sync),
    env: &dyn Env,
) -> Result<Vec<Selected>, Stop> {
    let held_out = ks.len() > 1 && criterion == Criterion::HeldOut;
    let mut jobs = Vec::new();
    for (frame, data) in frames.iter().enumerate() {
        for &k in ks {
            jobs.push(FitJob { frame, k, left_out: None });
            if held_out {
                jobs.extend((0..data.demos.len()).map(|d| FitJob { frame, k, left_out: Some(d) }));
            }
        }
    }
    let total = jobs.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let results = env.map(&jobs, &|job| {
        if env.cancelled() {
            return None;
        }
        let data = &frames[job.frame];
        let fail = |error| SelectError { frame: job.frame, k: job.k, error };
        let params = fit_params(job.k);
        let seed = env.seed(job);
        let result = match job.left_out {
            None => {
                let all: Vec<usize> = (0..data.demos.len()).collect();
                fit_gmm(&rows(data.time, data.demos, &all), &params, seed)
                    .map(|fit| JobResult::All(Box::new(fit)))
                    .map_err(fail)
            }
            Some(left) => {
                let train: Vec<usize> = (0..data.demos.len()).filter(|&d| d != left).collect();
                fit_gmm(&rows(data.time, data.demos, &train), &params, seed).map_err(fail).and_then(|(m, _)| {
                    let test = rows(data.time, data.demos, &[left]);
                    let ll = log_likelihood(&m, &test).map_err(fail)?;
                    Ok(JobResult::HeldOut(ll / test.nrows() as f64))
                })
            }
        };
        env.finished(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1, total);
        Some(result)
    });
    // Assemble in job order: the first failure (in that order) is the one reported.
    let mut it = jobs.iter().zip(results);
    let mut out = Vec::with_capacity(frames.len());
    for (frame, data) in frames.iter().enumerate() {
        let mut candidates = Vec::with_capacity(ks.len());
        let mut fits = Vec::with_capacity(ks.len());
        for &k in ks {
            let folds = if held_out { data.demos.len() } else { 0 };
            let mut all = None;
            let mut sum = 0.0;
            for _ in 0..=folds {
                let Some((job, result)) = it.next() else { return Err(Stop::Cancelled) };
                debug_assert!(job.frame == frame && job.k == k);
                match result {
                    None => return Err(Stop::Cancelled),
                    Some(Err(e)) => return Err(Stop::Fit(e)),
                    Some(Ok(JobResult::All(fit))) => all = Some(*fit),
                    Some(Ok(JobResult::HeldOut(ll))) => sum += ll,
                }
            }
            let Some((model, report)) = all else { return Err(Stop::Cancelled) };
            candidates.push(Scored {
                k,
                report: report.clone(),
                held_out_ll: held_out.then(|| sum / data.demos.len() as f64),
            });
            fits.push((model, report));
        }
        let score = |c: &Scored| match (criterion, c.held_out_ll) {
            (Criterion::HeldOut, Some(h)) => h,
            _ => -c.report.bic,
        };
        // The first best on ties (candidates in the order given).
        let mut best = 0;
        for (i, c) in candidates.iter().enumerate() {
            if score(c) > score(&candidates[best]) {
                best = i;
            }
        }
        let (model, fit) = fits.swap_remove(best);
        out.push(Selected { candidates, model, fit });
    }
    Ok(out)
}

/// The (t, y) rows of the given demos of one frame, demo after demo.
pub fn rows(time: &[f64], demos: &[Rows], which: &[usize]) -> DMatrix<f64> {
    let dims = demos.first().map_or(0, Rows::width);
    let n = which.len() * time.len();
    let mut m = DMatrix::zeros(n, dims + 1);
    let mut r = 0;
    for &d in which {
        for (t, y) in time.iter().zip(demos[d].iter()) {
            m[(r, 0)] = *t;
            for (j, v) in y.iter().enumerate() {
                m[(r, j + 1)] = *v;
            }
            r += 1;
        }
    }
    m
}

/// Runs jobs one after another, with seeds from a base seed and the job label (tests and benches).
pub struct Serial {
    pub seed: u64,
}

impl Env for Serial {
    fn seed(&self, job: &FitJob) -> u64 {
        let mut h = self.seed;
        for b in job.label().bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
        h
    }
    fn map(
        &self,
        jobs: &[FitJob],
        f: &(dyn Fn(&FitJob) -> Option<Result<JobResult, SelectError>> + Sync),
    ) -> Vec<Option<Result<JobResult, SelectError>>> {
        jobs.iter().map(f).collect()
    }
    fn finished(&self, _: usize, _: usize) {}
    fn cancelled(&self) -> bool {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::gmm::GmmInit;

    fn frame(demos: usize) -> (Vec<f64>, Vec<Rows>) {
        let time: Vec<f64> = (0..40).map(|i| f64::from(i) / 39.0).collect();
        let d = (0..demos).map(|d| time.iter().map(|t| [(3.0 * t).sin() + 0.02 * d as f64, t * t]).collect()).collect();
        (time, d)
    }

    fn params(k: usize) -> GmmFitParams {
        GmmFitParams { init: GmmInit::KMeans, restarts: 2, ..GmmFitParams::new(k) }
    }

    /// Runs the jobs in reverse order: the result must not depend on scheduling.
    struct Reversed;
    impl Env for Reversed {
        fn seed(&self, job: &FitJob) -> u64 {
            Serial { seed: 5 }.seed(job)
        }
        fn map(
            &self,
            jobs: &[FitJob],
            f: &(dyn Fn(&FitJob) -> Option<Result<JobResult, SelectError>> + Sync),
        ) -> Vec<Option<Result<JobResult, SelectError>>> {
            let mut out: Vec<_> = jobs.iter().rev().map(f).collect();
            out.reverse();
            out
        }
        fn finished(&self, _: usize, _: usize) {}
        fn cancelled(&self) -> bool {
            false
        }
    }

    #[test]
    fn held_out_selection_keeps_the_fit_on_all_demos_of_the_best_k_whatever_the_order() {
        let (time, demos) = frame(3);
        let frames = [FrameData { time: &time, demos: &demos }];
        let a = select(&frames, &[1, 2, 3], Criterion::HeldOut, &params, &Serial { seed: 5 }).unwrap();
        let b = select(&frames, &[1, 2, 3], Criterion::HeldOut, &params, &Reversed).unwrap();
        assert_eq!(a[0].model, b[0].model);
        let best =
            a[0].candidates.iter().max_by(|x, y| x.held_out_ll.unwrap().total_cmp(&y.held_out_ll.unwrap())).unwrap();
        assert_eq!(a[0].model.priors.len(), best.k);
        // The kept model is exactly the candidate's fit on all demos with that K's seed.
        let all: Vec<usize> = (0..3).collect();
        let job = FitJob { frame: 0, k: best.k, left_out: None };
        let (m, _) = fit_gmm(&rows(&time, &demos, &all), &params(best.k), Serial { seed: 5 }.seed(&job)).unwrap();
        assert_eq!(m, a[0].model);
    }

    #[test]
    fn labels_are_distinct_for_every_frame_k_and_fold() {
        let mut labels = Vec::new();
        for frame in 0..3 {
            for k in 1..4 {
                for left_out in [None, Some(0), Some(1)] {
                    labels.push(FitJob { frame, k, left_out }.label());
                }
            }
        }
        let n = labels.len();
        labels.sort();
        labels.dedup();
        assert_eq!(labels.len(), n);
        // The old scheme mixed frame and restart by xor, so (frame 0, restart 1) and (frame 1, restart 0) met.
        assert_ne!(
            FitJob { frame: 0, k: 1, left_out: Some(1) }.label(),
            FitJob { frame: 1, k: 1, left_out: Some(0) }.label()
        );
    }

    struct Stopped;
    impl Env for Stopped {
        fn seed(&self, _: &FitJob) -> u64 {
            0
        }
        fn map(
            &self,
            jobs: &[FitJob],
            f: &(dyn Fn(&FitJob) -> Option<Result<JobResult, SelectError>> + Sync),
        ) -> Vec<Option<Result<JobResult, SelectError>>> {
            jobs.iter().map(f).collect()
        }
        fn finished(&self, _: usize, _: usize) {}
        fn cancelled(&self) -> bool {
            true
        }
    }

    #[test]
    fn bic_picks_the_lowest_bic_and_cancellation_stops() {
        let (time, demos) = frame(2);
        let frames = [FrameData { time: &time, demos: &demos }];
        let s = select(&frames, &[1, 4], Criterion::Bic, &params, &Serial { seed: 1 }).unwrap();
        let min = s[0].candidates.iter().min_by(|a, b| a.report.bic.total_cmp(&b.report.bic)).unwrap();
        assert_eq!(s[0].model.priors.len(), min.k);
        assert!(s[0].candidates.iter().all(|c| c.held_out_ll.is_none()));
        assert_eq!(select(&frames, &[1, 2], Criterion::Bic, &params, &Stopped).unwrap_err(), Stop::Cancelled);
    }
}
