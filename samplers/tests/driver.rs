//! The driver: checkpoint round trip, resume identity, corrupt and foreign checkpoints,
//! the run journal, thread-count independence.

use pisces_core::{Likelihood, ModelError, Posterior};
use pisces_harness::LinearGaussian;
use pisces_samplers::driver::{
    self, CHECKPOINT_FILE, Checkpointing, JOURNAL_FILE, STEP_LOG_FILE, checkpoint_path, journal_path, no_observer,
    step_log_path,
};
use pisces_samplers::{
    Metropolis, MetropolisOptions, Progress, RunResult, SampleSet, Sampler, SamplerConfig, SamplerError, Silent,
    StepRecord, Tmcmc, TmcmcOptions,
};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// A sampler that fails in its `k`-th step (0-based), as a crash would.
struct Interrupt<S> {
    inner: S,
    left: AtomicUsize,
}

impl<S: Sampler> Sampler for Interrupt<S> {
    type State = S::State;
    type Diagnostics = S::Diagnostics;
    fn name(&self) -> &'static str {
        self.inner.name()
    }
    fn init(&self, post: &Posterior, p: &dyn Progress) -> Result<S::State, SamplerError> {
        self.inner.init(post, p)
    }
    fn step(
        &self,
        post: &Posterior,
        st: S::State,
        p: &dyn Progress,
    ) -> Result<(S::State, S::Diagnostics), SamplerError> {
        if self.left.fetch_sub(1, Ordering::SeqCst) == 0 {
            // Spend some evaluations first, as a real crash would.
            post.ln_likelihood(&vec![0.0; post.dim()]);
            return Err(SamplerError::Failed("interrupted".into()));
        }
        self.inner.step(post, st, p)
    }
    fn is_finished(&self, st: &S::State) -> bool {
        self.inner.is_finished(st)
    }
    fn step_samples(&self, st: &S::State) -> SampleSet {
        self.inner.step_samples(st)
    }
    fn accumulates(&self) -> bool {
        self.inner.accumulates()
    }
    fn finish(
        &self,
        post: &Posterior,
        st: &S::State,
        d: &[S::Diagnostics],
        draws: &[SampleSet],
    ) -> Result<RunResult, SamplerError> {
        self.inner.finish(post, st, d, draws)
    }
}

#[derive(Default)]
struct Recorder(Mutex<Vec<String>>);
impl Progress for Recorder {
    fn begin(&self, _: &str, _: u64) {}
    fn advance(&self, _: u64) {}
    fn end(&self, s: &str) {
        self.0.lock().unwrap().push(s.to_string());
    }
}

fn same(a: &RunResult, b: &RunResult) {
    assert_eq!(a.sampler, b.sampler);
    assert_eq!(a.names, b.names);
    assert_eq!(a.posterior, b.posterior);
    assert_eq!(a.log_evidence, b.log_evidence);
    // As JSON text, where the records' NaNs (`null`) compare equal.
    assert_eq!(serde_json::to_string(&a.steps).unwrap(), serde_json::to_string(&b.steps).unwrap());
    assert_eq!(serde_json::to_string(&a.diagnostics).unwrap(), serde_json::to_string(&b.diagnostics).unwrap());
    assert_eq!(a.counts, b.counts);
}

fn failing_problem() -> LinearGaussian {
    // θ_0 > 0.8 fails: some stored log-likelihoods are −∞.
    LinearGaussian { fail_above: Some(0.8), ..LinearGaussian::new(2, 6, 0.5, 1) }
}

fn tmcmc() -> Tmcmc {
    Tmcmc::new(TmcmcOptions { samples: 400, seed: 5, ..Default::default() }).unwrap()
}

fn metropolis() -> Metropolis {
    Metropolis::new(MetropolisOptions {
        chains: 3,
        iterations: 600,
        burn_in: 400,
        block: 250,
        seed: 2,
        ..Default::default()
    })
    .unwrap()
}

fn resume_identity<S: Sampler + Clone>(sampler: S, crash_at: usize) {
    let problem = failing_problem();
    let post = problem.posterior();
    let reference = driver::run(&sampler, &post, None, &Silent, &mut no_observer()).unwrap();
    assert!(reference.counts.failures > 0, "the test needs failed evaluations");

    let dir = tempfile::tempdir().unwrap();
    let cp = Checkpointing { dir: dir.path().to_path_buf(), fingerprint: "abc".into(), resume: false };
    let post = problem.posterior();
    let wrapped = Interrupt { inner: sampler.clone(), left: AtomicUsize::new(crash_at) };
    let mut seen = vec![];
    let err = driver::run(&wrapped, &post, Some(&cp), &Silent, &mut |i, _: &SampleSet, _: &StepRecord| {
        seen.push(i);
        Ok(())
    })
    .unwrap_err();
    assert!(err.to_string().contains("interrupted"));
    assert_eq!(seen, (0..crash_at).collect::<Vec<_>>());

    // Resume in a fresh process (fresh posterior, counts at zero).
    let post = problem.posterior();
    let rec = Recorder::default();
    let cp = Checkpointing { resume: true, ..cp };
    let mut seen = vec![];
    let resumed = driver::run(&sampler, &post, Some(&cp), &rec, &mut |i, _: &SampleSet, _: &StepRecord| {
        seen.push(i);
        Ok(())
    })
    .unwrap();
    assert_eq!(seen.first(), Some(&crash_at), "resumed at the interrupted step");
    assert!(rec.0.lock().unwrap().iter().any(|l| l.contains("resumed")));
    same(&reference, &resumed);
}

#[test]
fn tmcmc_resume_is_identical_to_an_uninterrupted_run() {
    resume_identity(tmcmc(), 2);
    resume_identity(tmcmc(), 0);
}

#[test]
fn metropolis_resume_is_identical_to_an_uninterrupted_run() {
    resume_identity(metropolis(), 1);
    resume_identity(metropolis(), 3);
}

/// Metropolis keeps its draws in the step log, not in the state: a run ten times as long
/// has a checkpoint of the same size (to a few bytes of varint counts) and a log ten times
/// as long.
#[test]
fn metropolis_checkpoint_size_does_not_grow_with_the_run() {
    let problem = LinearGaussian::new(2, 6, 0.5, 1);
    let sizes = |iterations: usize| {
        let s = Metropolis::new(MetropolisOptions { iterations, ..metropolis().options }).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let cp = Checkpointing { dir: dir.path().to_path_buf(), fingerprint: "n".into(), resume: false };
        let r = driver::run(&s, &problem.posterior(), Some(&cp), &Silent, &mut no_observer()).unwrap();
        assert_eq!(r.posterior.samples.len(), 3 * iterations);
        let len = |p: std::path::PathBuf| std::fs::metadata(p).unwrap().len();
        (len(checkpoint_path(dir.path())), len(step_log_path(dir.path())))
    };
    // 1000 and 10000 iterations in all: 4 and 40 blocks of 250, the last one full.
    let (cp_short, log_short) = sizes(600);
    let (cp_long, log_long) = sizes(9600);
    assert!(cp_long.abs_diff(cp_short) <= 32, "checkpoint {cp_short} vs {cp_long} bytes");
    assert!(log_long > 10 * log_short, "step log {log_short} vs {log_long} bytes");
    // Before format 2 the long run's checkpoint held its 28 800 draws (~1 MB).
    assert!(cp_long < 100_000, "checkpoint of {cp_long} bytes");
}

/// A crash after a step's record reached the log but before its checkpoint: the resumed run
/// drops the record, redoes the step and gives the uninterrupted run's result.
#[test]
fn metropolis_resume_after_a_crash_between_log_and_checkpoint() {
    let problem = failing_problem();
    let s = metropolis();
    let reference = driver::run(&s, &problem.posterior(), None, &Silent, &mut no_observer()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let cp = Checkpointing { dir: dir.path().to_path_buf(), fingerprint: "c".into(), resume: false };
    // The observer fails in step 2 (after the log append, before the checkpoint).
    let e = driver::run(&s, &problem.posterior(), Some(&cp), &Silent, &mut |i, _: &SampleSet, _: &StepRecord| {
        if i == 2 { Err(SamplerError::Failed("crash".into())) } else { Ok(()) }
    });
    assert!(e.is_err());
    let logged = std::fs::metadata(step_log_path(dir.path())).unwrap().len();
    let back = driver::load(&cp, &s).unwrap().unwrap();
    assert_eq!((back.steps_done, back.draws.len()), (2, 2));
    let cp = Checkpointing { resume: true, ..cp };
    let resumed = driver::run(&s, &problem.posterior(), Some(&cp), &Silent, &mut no_observer()).unwrap();
    same(&reference, &resumed);
    assert!(std::fs::metadata(step_log_path(dir.path())).unwrap().len() > logged);
}

/// A step log that is missing, cut short, or changed is refused on resume, naming it.
#[test]
fn damaged_step_logs_are_refused() {
    let problem = LinearGaussian::new(2, 6, 0.5, 1);
    let s = metropolis();
    let dir = tempfile::tempdir().unwrap();
    let cp = Checkpointing { dir: dir.path().to_path_buf(), fingerprint: "d".into(), resume: true };
    let stop = Interrupt { inner: s.clone(), left: AtomicUsize::new(3) };
    assert!(driver::run(&stop, &problem.posterior(), Some(&cp), &Silent, &mut no_observer()).is_err());
    let path = step_log_path(dir.path());
    let good = std::fs::read(&path).unwrap();
    let load = || driver::load(&cp, &s).map(|l| l.map(|l| l.steps_done));
    assert_eq!(load().unwrap(), Some(3));
    let mut bad = good.clone();
    let k = bad.len() - 5;
    bad[k] ^= 1;
    std::fs::write(&path, &bad).unwrap();
    let e = load().unwrap_err().to_string();
    assert!(e.contains("checkpoint.steps") && e.contains("checksum"), "{e}");
    std::fs::write(&path, &good[..good.len() - 1]).unwrap();
    let e = load().unwrap_err().to_string();
    assert!(e.contains("truncated"), "{e}");
    std::fs::remove_file(&path).unwrap();
    let e = load().unwrap_err().to_string();
    assert!(e.contains("cannot read the step log"), "{e}");
    // Bytes after the checkpoint's part (a step that was never checkpointed) are fine.
    let mut longer = good.clone();
    longer.extend_from_slice(b"half a record");
    std::fs::write(&path, &longer).unwrap();
    assert_eq!(load().unwrap(), Some(3));
    let finished = driver::run(&s, &problem.posterior(), Some(&cp), &Silent, &mut no_observer()).unwrap();
    let plain = driver::run(&s, &problem.posterior(), None, &Silent, &mut no_observer()).unwrap();
    same(&plain, &finished);
}

/// A likelihood slow enough to be journaled (1 ms a run), counting the runs it really makes.
#[derive(Debug)]
struct Slow {
    inner: LinearGaussian,
    runs: Arc<AtomicUsize>,
}

impl Likelihood for Slow {
    fn param_names(&self) -> Vec<String> {
        self.inner.param_names()
    }
    fn ln_likelihood(&self, theta: &[f64]) -> Result<f64, ModelError> {
        std::thread::sleep(std::time::Duration::from_millis(1));
        self.runs.fetch_add(1, Ordering::SeqCst);
        self.inner.ln_likelihood(theta)
    }
}

/// The run journal: a run killed after a step's evaluations but before its checkpoint
/// resumes without running the model for any of them and gives the uninterrupted run's
/// bits; a fresh run ignores an old journal; a finished run leaves none behind.
#[test]
fn a_resumed_step_repeats_none_of_its_journaled_runs() {
    let problem = LinearGaussian::new(2, 6, 0.5, 1);
    let s = Tmcmc::new(TmcmcOptions { samples: 60, seed: 9, ..Default::default() }).unwrap();
    // Two threads: 0.5 ms per finished point, slow enough to be journaled on any machine.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    // (result or error, model runs made) of a run of `s`, killed in step 2 if `kill`.
    let run_with = |cp: Option<&Checkpointing>, kill: bool, progress: &dyn Progress| {
        let runs = Arc::new(AtomicUsize::new(0));
        let lik = Slow { inner: problem.clone(), runs: runs.clone() };
        let post = Posterior::new(Box::new(problem.prior()), Box::new(lik)).unwrap();
        let r = pool.install(|| {
            driver::run(&s, &post, cp, progress, &mut |i, _: &SampleSet, _: &StepRecord| {
                if kill && i == 2 { Err(SamplerError::Failed("killed".into())) } else { Ok(()) }
            })
        });
        (r, runs.load(Ordering::SeqCst))
    };
    let run = |cp: Option<&Checkpointing>, kill: bool| run_with(cp, kill, &Silent);
    let (reference, total) = run(None, false);
    let reference = reference.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let cp = Checkpointing { dir: dir.path().to_path_buf(), fingerprint: "j".into(), resume: false };
    let (killed, first) = run(Some(&cp), true);
    assert!(killed.is_err());
    let back = driver::load(&cp, &s).unwrap().unwrap();
    assert_eq!(back.steps_done, 2);
    let step2 = first - back.counts.evaluations as usize;
    let journaled = pisces_core::journal::count_records(&journal_path(dir.path())).unwrap();
    assert!(step2 > 0 && journaled == step2, "step 2 ran {step2} evaluations, {journaled} journaled");

    // A fresh run in a copy of the directory starts its journal afresh: every run is made.
    let fresh_dir = tempfile::tempdir().unwrap();
    for f in [CHECKPOINT_FILE, STEP_LOG_FILE, JOURNAL_FILE] {
        std::fs::copy(dir.path().join(f), fresh_dir.path().join(f)).unwrap();
    }
    let fresh = Checkpointing { dir: fresh_dir.path().to_path_buf(), ..cp.clone() };
    let (r, runs) = run(Some(&fresh), false);
    same(&reference, &r.unwrap());
    assert_eq!(runs, total);

    // The resumed run makes none of step 2's runs again, and says so.
    let rec = Recorder::default();
    let (resumed, second) = run_with(Some(&Checkpointing { resume: true, ..cp }), false, &rec);
    let said = format!("the run journal holds {step2} finished evaluation(s)");
    assert!(rec.0.lock().unwrap().iter().any(|l| l.contains(&said)), "{:?}", rec.0.lock().unwrap());
    same(&reference, &resumed.unwrap());
    assert_eq!(first + second, total, "killed {first} + resumed {second} runs, uninterrupted {total}");
    assert!(!journal_path(dir.path()).exists(), "a finished run leaves no journal");
}

#[test]
fn checkpoint_round_trip_keeps_negative_infinity() {
    let problem = failing_problem();
    let post = problem.posterior();
    let s = tmcmc();
    let st = s.init(&post, &Silent).unwrap();
    assert!(st.ln_likelihood.contains(&f64::NEG_INFINITY));
    let (st1, d1) = s.step(&post, st, &Silent).unwrap();
    let counts = post.counts();
    // The same init and step through the driver, stopped after the step's checkpoint.
    let dir = tempfile::tempdir().unwrap();
    let cp = Checkpointing { dir: dir.path().join("run"), fingerprint: "f".into(), resume: false };
    let stop = Interrupt { inner: s.clone(), left: AtomicUsize::new(1) };
    assert!(driver::run(&stop, &problem.posterior(), Some(&cp), &Silent, &mut no_observer()).is_err());
    let back = driver::load(&cp, &s).unwrap().unwrap();
    assert_eq!(back.state, st1);
    assert_eq!(back.diagnostics, vec![d1]);
    assert_eq!(back.steps_done, 1);
    assert_eq!(back.counts, counts, "the interrupted step's evaluation is not counted");
    assert!(back.draws.is_empty(), "TMCMC keeps no draws in the step log");
    assert!(!dir.path().join("run/.checkpoint.bin.tmp").exists());
}

#[test]
fn corrupt_truncated_and_foreign_checkpoints_are_refused() {
    let problem = LinearGaussian::new(2, 6, 0.5, 1);
    let post = problem.posterior();
    let s = tmcmc();
    let dir = tempfile::tempdir().unwrap();
    let cp = Checkpointing { dir: dir.path().to_path_buf(), fingerprint: "one".into(), resume: false };
    let stop = Interrupt { inner: s.clone(), left: AtomicUsize::new(1) };
    assert!(driver::run(&stop, &post, Some(&cp), &Silent, &mut no_observer()).is_err());
    let path = checkpoint_path(dir.path());
    let good = std::fs::read(&path).unwrap();
    let resume = Checkpointing { resume: true, ..cp.clone() };
    let run = |c: &Checkpointing| driver::run(&s, &problem.posterior(), Some(c), &Silent, &mut no_observer());

    // Another fingerprint.
    let other = Checkpointing { fingerprint: "two".into(), ..resume.clone() };
    let e = run(&other).unwrap_err().to_string();
    assert!(e.contains("different configuration or data") && e.contains("--out"), "{e}");
    // Another sampler.
    let e = driver::run(&metropolis(), &problem.posterior(), Some(&resume), &Silent, &mut no_observer())
        .unwrap_err()
        .to_string();
    assert!(e.contains("sampler `tmcmc`") && e.contains("different configuration"), "{e}");
    // A flipped byte in the payload.
    let mut bad = good.clone();
    let k = bad.len() - 10;
    bad[k] ^= 0x40;
    std::fs::write(&path, &bad).unwrap();
    let e = run(&resume).unwrap_err().to_string();
    assert!(e.contains("checksum"), "{e}");
    // Truncated.
    std::fs::write(&path, &good[..good.len() / 2]).unwrap();
    let e = run(&resume).unwrap_err().to_string();
    assert!(e.contains("truncated"), "{e}");
    std::fs::write(&path, &good[..5]).unwrap();
    assert!(run(&resume).unwrap_err().to_string().contains("truncated"));
    // Not a checkpoint at all.
    std::fs::write(&path, b"hello, this is not a checkpoint file at all, really not").unwrap();
    assert!(run(&resume).unwrap_err().to_string().contains("not a Pisces checkpoint"));
    // The good one still works.
    std::fs::write(&path, &good).unwrap();
    assert!(run(&resume).is_ok());
}

#[test]
fn resume_without_checkpoint_starts_fresh() {
    let problem = LinearGaussian::new(2, 6, 0.5, 1);
    let dir = tempfile::tempdir().unwrap();
    let cp = Checkpointing { dir: dir.path().join("new"), fingerprint: "x".into(), resume: true };
    let rec = Recorder::default();
    let cfg: Box<dyn SamplerConfig> = Box::new(TmcmcOptions { samples: 300, ..Default::default() });
    let r = cfg.run(&problem.posterior(), Some(&cp), &rec, &mut no_observer()).unwrap();
    assert!(rec.0.lock().unwrap()[0].contains("starting a fresh run"));
    assert!(checkpoint_path(&cp.dir).exists());
    let plain = cfg.run(&problem.posterior(), None, &Silent, &mut no_observer()).unwrap();
    same(&r, &plain);
}

#[test]
fn results_do_not_depend_on_the_number_of_threads() {
    let problem = failing_problem();
    let run_with = |threads: usize, cfg: &dyn SamplerConfig| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| cfg.run(&problem.posterior(), None, &Silent, &mut no_observer()).unwrap())
    };
    let configs: [Box<dyn SamplerConfig>; 2] = [
        Box::new(TmcmcOptions { samples: 500, seed: 3, ..Default::default() }),
        Box::new(MetropolisOptions { chains: 4, iterations: 500, burn_in: 300, block: 200, ..Default::default() }),
    ];
    for cfg in configs.iter().map(|c| c.as_ref()) {
        same(&run_with(1, cfg), &run_with(2, cfg));
        same(&run_with(1, cfg), &run_with(3, cfg));
    }
}

#[test]
fn observer_sees_every_step_and_can_stop_the_run() {
    let problem = LinearGaussian::new(2, 6, 0.5, 1);
    let s = tmcmc();
    let mut steps = vec![];
    let r = driver::run(&s, &problem.posterior(), None, &Silent, &mut |i, set: &SampleSet, d: &StepRecord| {
        assert_eq!(set.samples.len(), 400);
        assert_eq!(d.summary.index, i + 1);
        steps.push(i);
        Ok(())
    })
    .unwrap();
    assert_eq!(steps.len(), r.steps.len());
    let e = driver::run(&s, &problem.posterior(), None, &Silent, &mut |_, _: &SampleSet, _: &StepRecord| {
        Err(SamplerError::Failed("stop".into()))
    });
    assert!(e.unwrap_err().to_string().contains("stop"));
}

/// Rewrite a run directory's checkpoint and step log in the version-1 layout (as committed
/// run directories hold them, `pisces_core::framed`): the same payloads, framed the old way.
fn to_version_one(dir: &std::path::Path) {
    use pisces_core::framed::{self, CHECKPOINT, STEP_LOG};
    use sha2::Digest as _;
    let payload = CHECKPOINT.read_single(&std::fs::read(checkpoint_path(dir)).unwrap()).unwrap();
    let mut cp = b"PSCKPT01".to_vec();
    cp.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    cp.extend_from_slice(&sha2::Sha256::digest(&payload));
    cp.extend_from_slice(&payload);
    std::fs::write(checkpoint_path(dir), cp).unwrap();
    let log = std::fs::read(step_log_path(dir)).unwrap();
    let mut r = framed::Reader::from_slice(&log, STEP_LOG).unwrap();
    let mut old = b"PSSTEP01".to_vec();
    while let Some(p) = r.next_record().unwrap() {
        old.extend_from_slice(&(p.len() as u64).to_le_bytes());
        old.extend_from_slice(&p);
    }
    std::fs::write(step_log_path(dir), old).unwrap();
}

fn magic(p: std::path::PathBuf) -> Vec<u8> {
    std::fs::read(p).unwrap()[..8].to_vec()
}

/// A run directory of the version-1 layout resumes: an unfinished run continues to the
/// uninterrupted run's bits and leaves both files in the current format; a finished one
/// re-summarises without rewriting either.
#[test]
fn a_version_one_run_directory_resumes() {
    let problem = failing_problem();
    let s = metropolis();
    {
        let reference = driver::run(&s, &problem.posterior(), None, &Silent, &mut no_observer()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let cp = Checkpointing { dir: dir.path().to_path_buf(), fingerprint: "v1".into(), resume: true };
        let stop = Interrupt { inner: s.clone(), left: AtomicUsize::new(2) };
        assert!(driver::run(&stop, &problem.posterior(), Some(&cp), &Silent, &mut no_observer()).is_err());
        to_version_one(dir.path());
        assert_eq!(magic(checkpoint_path(dir.path())), b"PSCKPT01");
        assert_eq!(driver::load(&cp, &s).unwrap().unwrap().steps_done, 2);
        let resumed = driver::run(&s, &problem.posterior(), Some(&cp), &Silent, &mut no_observer()).unwrap();
        same(&reference, &resumed);
        assert_eq!(magic(checkpoint_path(dir.path())), b"PSCKPT02");
        assert_eq!(magic(step_log_path(dir.path())), b"PSSTEP02");

        // Finished, in version 1: re-summarised from it, neither file rewritten.
        to_version_one(dir.path());
        let before = (std::fs::read(checkpoint_path(dir.path())).unwrap(), std::fs::read(step_log_path(dir.path())));
        let again = driver::run(&s, &problem.posterior(), Some(&cp), &Silent, &mut no_observer()).unwrap();
        same(&reference, &again);
        let after = (std::fs::read(checkpoint_path(dir.path())).unwrap(), std::fs::read(step_log_path(dir.path())));
        assert!(before.0 == after.0 && before.1.unwrap() == after.1.unwrap(), "a re-summarise rewrote a file");
    }
}

/// A checkpoint or step log with a huge record length, or of a version this Pisces does not
/// know, is refused with a message naming it (no allocation of the length, no panic).
#[test]
fn damaged_lengths_and_unknown_versions_are_refused() {
    let problem = LinearGaussian::new(2, 6, 0.5, 1);
    let s = metropolis();
    let dir = tempfile::tempdir().unwrap();
    let cp = Checkpointing { dir: dir.path().to_path_buf(), fingerprint: "h".into(), resume: true };
    let stop = Interrupt { inner: s.clone(), left: AtomicUsize::new(2) };
    assert!(driver::run(&stop, &problem.posterior(), Some(&cp), &Silent, &mut no_observer()).is_err());
    let load = || driver::load(&cp, &s).map(|l| l.map(|l| l.steps_done));
    for (path, name) in [(checkpoint_path(dir.path()), CHECKPOINT_FILE), (step_log_path(dir.path()), STEP_LOG_FILE)] {
        let good = std::fs::read(&path).unwrap();
        for (at, bytes, what) in [
            (8, u64::MAX.to_le_bytes().to_vec(), "over the limit"),
            (8, (1u64 << 31).to_le_bytes().to_vec(), "truncated"),
            (6, b"09".to_vec(), "format version 9"),
        ] {
            let mut bad = good.clone();
            bad[at..at + bytes.len()].copy_from_slice(&bytes);
            std::fs::write(&path, &bad).unwrap();
            let e = load().unwrap_err().to_string();
            assert!(e.contains(name) && e.contains(what), "{e}");
        }
        std::fs::write(&path, &good).unwrap();
        assert_eq!(load().unwrap(), Some(2));
    }
}
