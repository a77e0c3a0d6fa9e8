//! Rounds of parallel work in which each round's items come from the answers of the round before (a swarm's
//! iterations), with a thread that runs out of items lent to a guess at an item of the next round. A guess does not
//! hold its round up: it runs on while the next round starts on the other threads, and when the next round has an
//! item with the guess's key, that item takes the guess's answer (waiting for it if need be) instead of computing it
//! again. So the answers
//! are those of computing every round's items in turn, whatever the threads, the timing and the guesses, as long as
//! an answer is a function of its item's key.
//!
//! See [`crate::StageContext::rounds`].

use std::collections::{HashMap, VecDeque};
use std::sync::{Mutex, MutexGuard, PoisonError};

/// The work of [`run`]: how to answer an item, the bytes its answer depends on, and how to guess.
pub trait Rounds: Sync {
    type Item: Clone + Send + Sync;
    type Answer: Send + Sync;
    /// What a guess needs to know of the round it guesses from (the caller's state at that round); held under a lock,
    /// so [`Self::guess`] may change it (to remember what it has guessed).
    type Guesser: Send;

    /// The item's answer: a function of [`Self::key`] of the item alone.
    fn answer(&self, item: &Self::Item) -> Self::Answer;

    /// The bytes that decide the item's answer.
    fn key(&self, item: &Self::Item) -> Vec<u8>;

    /// An item that the next round may have, from the answers of this round in so far (`None` for those still out);
    /// `None` when there is nothing (more) worth guessing. Called with the work's lock held: keep it short.
    fn guess(&self, guesser: &mut Self::Guesser, known: &[Option<&Self::Answer>]) -> Option<Self::Item>;
}

struct Inner<R: Rounds, E> {
    /// Every item's answer so far, by slot (one slot per item computed or guessed).
    answers: Vec<Option<R::Answer>>,
    /// This round's items and their slots, in the round's order.
    items: Vec<R::Item>,
    round: Vec<usize>,
    /// Items of this round that no thread has taken yet.
    pending: VecDeque<(usize, R::Item)>,
    /// Guesses made in this round, by key: the slots the next round may take over.
    guesses: HashMap<Vec<u8>, usize>,
    /// `None` while the next round is being made, and once the rounds end.
    guesser: Option<R::Guesser>,
    /// Threads working (spawned and not returned, the calling one included).
    workers: usize,
    /// Set when the rounds end: by `next` stopping (`Ok`) or failing.
    end: Option<Result<(), E>>,
}

/// What `next` gives: the next round, or `None` to stop.
type Next<R> = Option<(Vec<<R as Rounds>::Item>, <R as Rounds>::Guesser)>;

struct Shared<'r, R: Rounds, E, F> {
    work: &'r R,
    threads: usize,
    inner: Mutex<Inner<R, E>>,
    next: Mutex<F>,
    cancelled: &'r (dyn Fn() -> bool + Sync),
}

impl<R, E, F> Shared<'_, R, E, F>
where
    R: Rounds,
    E: Send,
    F: FnMut(Vec<R::Item>, Vec<R::Answer>) -> Result<Next<R>, E> + Send,
{
    fn lock(&self) -> MutexGuard<'_, Inner<R, E>> {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Makes `items` the round, each taking over a guess with its key (the first item with that key) or pending;
    /// returns how many threads to spawn so that `threads` work.
    fn start(&self, inner: &mut Inner<R, E>, items: Vec<R::Item>, guesser: R::Guesser) -> usize {
        let mut guessed = std::mem::take(&mut inner.guesses);
        inner.round.clear();
        for item in &items {
            let slot = guessed.remove(&self.work.key(item)).unwrap_or_else(|| {
                inner.answers.push(None);
                inner.pending.push_back((inner.answers.len() - 1, item.clone()));
                inner.answers.len() - 1
            });
            inner.round.push(slot);
        }
        inner.items = items;
        inner.guesser = Some(guesser);
        let spawn = self.threads.saturating_sub(inner.workers);
        inner.workers += spawn;
        spawn
    }

    /// The next item for a free thread: one of this round's, or else a guess.
    fn take(&self, inner: &mut Inner<R, E>) -> Option<(usize, R::Item)> {
        if inner.end.is_some() || (self.cancelled)() {
            return None;
        }
        if let Some(job) = inner.pending.pop_front() {
            return Some(job);
        }
        let known: Vec<Option<&R::Answer>> = inner.round.iter().map(|&s| inner.answers[s].as_ref()).collect();
        let item = self.work.guess(inner.guesser.as_mut()?, &known)?;
        let key = self.work.key(&item);
        if inner.guesses.contains_key(&key) {
            return None;
        }
        let slot = inner.answers.len();
        inner.answers.push(None);
        inner.guesses.insert(key, slot);
        Some((slot, item))
    }

    /// A thread: takes items and guesses until there are none, then returns. The thread whose answer completes a
    /// round makes the next one (so a guess still running holds nothing up) and spawns threads for it.
    fn work<'s>(&'s self, scope: &rayon::Scope<'s>) {
        loop {
            let job = {
                let mut inner = self.lock();
                let job = self.take(&mut inner);
                if job.is_none() {
                    inner.workers -= 1;
                }
                job
            };
            let Some((slot, item)) = job else { return };
            let answer = self.work.answer(&item);
            let mut inner = self.lock();
            inner.answers[slot] = Some(answer);
            self.advance(scope, inner);
        }
    }

    /// While the round is answered: hands it to `next` and starts the one it gives (which guesses made before
    /// may have answered already).
    fn advance<'s>(&'s self, scope: &rayon::Scope<'s>, mut inner: MutexGuard<'s, Inner<R, E>>) {
        loop {
            if inner.guesser.is_none() || inner.round.iter().any(|&s| inner.answers[s].is_none()) {
                return;
            }
            inner.guesser = None;
            let round = std::mem::take(&mut inner.round);
            let answers: Vec<R::Answer> = round.iter().filter_map(|&s| inner.answers[s].take()).collect();
            let items = std::mem::take(&mut inner.items);
            drop(inner);
            if (self.cancelled)() {
                return;
            }
            let next = (self.next.lock().unwrap_or_else(PoisonError::into_inner))(items, answers);
            inner = self.lock();
            match next {
                Ok(Some((items, guesser))) if !items.is_empty() => {
                    for _ in 0..self.start(&mut inner, items, guesser) {
                        scope.spawn(move |s| self.work(s));
                    }
                }
                Ok(_) => {
                    inner.end = Some(Ok(()));
                    return;
                }
                Err(e) => {
                    inner.end = Some(Err(e));
                    return;
                }
            }
        }
    }
}

/// Runs rounds on `threads` threads (the calling one among them) from `first` (a round's items and its guesser):
/// `next` takes each round's items and answers, in order, and gives the next round, or `None` to stop. Returns
/// when `next` stops or fails, or when `cancelled()` (some items then have no answer, and `next` is not called).
/// An empty round is not run: it ends the rounds.
pub fn run<R, E, F>(
    threads: usize,
    work: &R,
    first: (Vec<R::Item>, R::Guesser),
    next: F,
    cancelled: &(dyn Fn() -> bool + Sync),
) -> Result<(), E>
where
    R: Rounds,
    E: Send,
    F: FnMut(Vec<R::Item>, Vec<R::Answer>) -> Result<Next<R>, E> + Send,
{
    if first.0.is_empty() {
        return Ok(());
    }
    let shared = Shared {
        work,
        threads: threads.max(1),
        inner: Mutex::new(Inner {
            answers: Vec::new(),
            items: Vec::new(),
            round: Vec::new(),
            pending: VecDeque::new(),
            guesses: HashMap::new(),
            guesser: None,
            workers: 0,
            end: None,
        }),
        next: Mutex::new(next),
        cancelled,
    };
    let shared = &shared;
    rayon::scope(|s| {
        let spawn = {
            let mut inner = shared.lock();
            shared.start(&mut inner, first.0, first.1)
        };
        // This thread is one of them.
        for _ in 1..spawn {
            s.spawn(move |s| shared.work(s));
        }
        shared.work(s);
    });
    shared.lock().end.take().unwrap_or(Ok(()))
}

#[cfg(test)]
mod tests {
    use super::{Rounds, run};
    use std::sync::{Barrier, Mutex};
    use std::time::Duration;

    /// Rounds of numbers: an item's answer is its square (wrapping; after `ms` milliseconds), the next round is the last
    /// one's answers plus one. A guess (at most one per item of the round) takes an answer in and adds `off` to it
    /// (0: the right guess). `answered` records every item answered.
    struct Squares {
        ms: u64,
        off: u64,
        answered: Mutex<Vec<u64>>,
        guessed: Mutex<usize>,
        /// With more than one thread, the first round's first two items wait for each other, so that two threads
        /// are at work when the third item starts and the other one must guess (whatever the machine's load).
        both: Option<Barrier>,
    }

    impl Squares {
        fn new(threads: usize, ms: u64, off: u64) -> Self {
            let both = (threads > 1).then(|| Barrier::new(2));
            Self { ms, off, answered: Mutex::new(Vec::new()), guessed: Mutex::new(0), both }
        }
    }

    impl Rounds for Squares {
        type Item = u64;
        type Answer = u64;
        type Guesser = Vec<bool>;
        fn answer(&self, item: &u64) -> u64 {
            if let Some(b) = &self.both
                && (*item == 2 || *item == 3)
            {
                b.wait();
            }
            std::thread::sleep(Duration::from_millis(self.ms));
            self.answered.lock().unwrap().push(*item);
            item.wrapping_mul(*item)
        }
        fn key(&self, item: &u64) -> Vec<u8> {
            item.to_le_bytes().to_vec()
        }
        fn guess(&self, taken: &mut Vec<bool>, known: &[Option<&u64>]) -> Option<u64> {
            let i = (0..known.len()).find(|&i| known[i].is_some() && !taken[i])?;
            taken[i] = true;
            *self.guessed.lock().unwrap() += 1;
            Some(known[i].copied()? + 1 + self.off)
        }
    }

    /// The rounds' answers (3 items, 4 rounds) on a pool of `threads`, the items answered and the guesses made.
    fn rounds(threads: usize, ms: u64, off: u64) -> (Vec<Vec<u64>>, Vec<u64>, usize) {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let work = Squares::new(threads, ms, off);
        let mut seen = Vec::new();
        pool.install(|| {
            run(
                threads,
                &work,
                (vec![2, 3, 4], vec![false; 3]),
                |_items, answers| {
                    let next: Vec<u64> = answers.iter().map(|a| a + 1).collect();
                    seen.push(answers);
                    Ok::<_, ()>((seen.len() < 4).then(|| (next, vec![false; 3])))
                },
                &|| false,
            )
        })
        .unwrap();
        (seen, work.answered.into_inner().unwrap(), work.guessed.into_inner().unwrap())
    }

    #[test]
    fn the_answers_are_those_of_one_thread_whatever_the_guesses() {
        let (one, answered, guessed) = rounds(1, 0, 0);
        assert_eq!(
            one,
            [vec![4, 9, 16], vec![25, 100, 289], vec![676, 10201, 84100], vec![458_329, 104_080_804, 7_072_978_201]]
        );
        // One thread never guesses: each of the 12 items once.
        assert_eq!((answered.len(), guessed), (12, 0));
        for off in [0, 7] {
            for ms in [0, 30] {
                assert_eq!(rounds(2, ms, off).0, one, "off {off}, {ms} ms");
                assert_eq!(rounds(3, ms, off).0, one, "off {off}, {ms} ms");
            }
        }
    }

    #[test]
    fn a_right_guess_is_answered_once_and_a_wrong_one_is_not_used() {
        // 3 items of 60 ms on 2 threads: while the third runs alone, the other thread guesses the next round's first
        // item; when the guess is right the round takes its answer, so no item is answered twice.
        let (_, answered, guessed) = rounds(2, 60, 0);
        assert!(guessed > 0);
        let mut unique = answered.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), answered.len(), "an item answered twice: {answered:?}");
        assert!(answered.len() <= 12 + 3, "{answered:?}");
        // Guesses that are always wrong: every item is still answered, and some guesses besides.
        let (_, all, _) = rounds(1, 0, 0);
        let (_, answered, _) = rounds(2, 60, 7);
        assert!(answered.len() > 12, "no guess was made: {answered:?}");
        for item in &all {
            assert!(answered.contains(item), "{item} missing from {answered:?}");
        }
    }

    #[test]
    fn a_failing_round_stops_the_rounds_with_its_error() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let work = Squares::new(2, 10, 0);
        let mut calls = 0;
        let r = pool.install(|| {
            run(
                2,
                &work,
                (vec![2, 3, 5], vec![false; 3]),
                |_, _| {
                    calls += 1;
                    Err("round failed")
                },
                &|| false,
            )
        });
        assert_eq!((r, calls), (Err("round failed"), 1));
        // Cancelled before anything: no round ends.
        let r = pool.install(|| run(2, &work, (vec![2], vec![false]), |_, _| Err("no"), &|| true));
        assert_eq!(r, Ok(()));
    }
}
