//! The MPI backend end to end (compiled only with `--features mpi`; `.ci/run` runs it after
//! `scripts/install-mpi.sh`): `mpirun -n K pisces run` writes byte-identical results to a
//! run on threads alone for K = 2 and 3 (TMCMC with both kernels, Metropolis, the surrogate,
//! bridge sampling, a design file and data shipped to the workers, failed evaluations in a
//! C plug-in); a rank killed mid-run ends the run with a message and an intact checkpoint,
//! which resumes to the same bytes on threads alone, and a threads-only checkpoint resumes
//! under MPI; bad input under mpirun exits 2 and stops the workers.
//!
//! Ranks oversubscribe this machine's cores and talk over shared memory and loopback only.

mod cli_common;
use cli_common::*;
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// `mpirun -n K pisces ARGS` in `dir`, on this machine only.
fn mpirun(k: usize, dir: &Path, args: &[&str]) -> Command {
    let mut c = Command::new("mpirun");
    c.args(["-n", &k.to_string(), "--oversubscribe"])
        .args([
            "--mca",
            "btl",
            "self,vader,tcp",
            "--mca",
            "btl_tcp_if_include",
            "lo",
            "--mca",
            "oob_tcp_if_include",
            "lo",
        ])
        .arg(env!("CARGO_BIN_EXE_pisces"))
        .args(args)
        .current_dir(dir)
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .env_remove("RAYON_NUM_THREADS");
    c
}

fn mpirun_out(k: usize, dir: &Path, args: &[&str]) -> Output {
    mpirun(k, dir, args).output().expect("mpirun runs (scripts/install-mpi.sh installs it)")
}

/// The result files and the checkpoint of two run directories are the same bytes.
fn assert_same_run(a: &Path, b: &Path) {
    assert_same_results(a, b);
    assert!(
        std::fs::read(a.join("checkpoint.bin")).unwrap() == std::fs::read(b.join("checkpoint.bin")).unwrap(),
        "the checkpoints of {} and {} differ",
        a.display(),
        b.display()
    );
}

/// Run `args` (with `--out` added) on threads and under 2 and 3 ranks; all the same bytes.
fn same_under_ranks(d: &Path, name: &str, args: &[&str]) {
    fn with_out<'a>(args: &[&'a str], out: &'a str) -> Vec<&'a str> {
        [args, &["--out", out, "-q"]].concat()
    }
    let threads = format!("{name}_threads");
    assert_ok(&run_in(d, &with_out(args, &threads)));
    for k in [2, 3] {
        let out = format!("{name}_{k}");
        let o = mpirun_out(k, d, &with_out(args, &out));
        assert_ok(&o);
        assert_same_run(&d.join(format!("{name}_threads")), &d.join(&out));
        let timing = read_json(&d.join(&out).join("timing.json"));
        assert_eq!(timing["invocations"][0]["ranks"].as_u64(), Some(k as u64), "{name}: {timing}");
    }
}

#[test]
fn ranks_give_the_bytes_of_threads() {
    let dir = tempdir();
    let d = dir.path();
    let toy = |f: &str| root().join("examples/toy").join(f).display().to_string();
    let banana = toy("banana.toml");
    same_under_ranks(d, "adaptive", &["run", &banana, "--set", "sampler.samples=400", "--bridge"]);
    same_under_ranks(
        d,
        "paper",
        &[
            "run",
            &banana,
            "--set",
            "sampler.samples=300",
            "--set",
            "sampler.kernel=\"paper\"",
            "--set",
            "sampler.burn_in=1",
            "--set",
            "sampler.max_chain_length=3",
        ],
    );
    same_under_ranks(
        d,
        "surrogate",
        &["run", &toy("mixture.toml"), "--set", "sampler.samples=400", "--set", "sampler.surrogate.tolerance=0.1"],
    );
    copy_data("line.csv", d);
    let metropolis = std::fs::read_to_string(data("line.toml")).unwrap().replace(
        "[sampler]\ntype = \"tmcmc\"\nsamples = 400\nseed = 3",
        "[sampler]\ntype = \"metropolis\"\nchains = 3\niterations = 300\nburn_in = 200\nblock = 100\nseed = 3",
    );
    assert!(metropolis.contains("metropolis"));
    std::fs::write(d.join("metropolis.toml"), metropolis).unwrap();
    same_under_ranks(d, "metropolis", &["run", "metropolis.toml", "--bridge"]);
    // A design file and a data file, read by rank 0 only and shipped to the workers.
    write_slow_problem(d, 500);
    same_under_ranks(d, "shipped", &["run", "slow.toml", "--set", "sampler.samples=200"]);
}

#[test]
fn failed_evaluations_on_workers_count_as_on_threads() {
    let dir = tempdir();
    let d = dir.path();
    copy_data("line.csv", d);
    cc(d, "models/tests/plugins/broken.c", "fail", &["FAIL_EVALUATE"]);
    std::fs::write(d.join("fail.toml"), line_with("[model]\ntype = \"plugin\"\nlibrary = \"libfail.so\"\n")).unwrap();
    // The plug-in fails (status 7) for a < 0: half of the prior.
    same_under_ranks(d, "fail", &["run", "fail.toml", "--set", "sampler.samples=200"]);
    let s = read_json(&d.join("fail_3/summary.json"));
    assert!(s["evaluations"]["failures"].as_u64().unwrap() > 0, "{s}");
    let o = mpirun_out(2, d, &["run", "fail.toml", "--set", "sampler.samples=200", "--out", "noisy"]);
    assert_ok(&o);
    assert!(stderr(&o).contains("status 7"), "the first failure's message crosses ranks: {}", stderr(&o));
}

/// Children of `parent` (from /proc).
fn children(parent: u32) -> Vec<u32> {
    let mut v = vec![];
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else { continue };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else { continue };
        // pid (comm) state ppid ...: comm may hold spaces, so split after the last ')'.
        let ppid = stat.rsplit_once(')').and_then(|(_, rest)| rest.split_whitespace().nth(1)?.parse::<u32>().ok());
        if ppid == Some(parent) {
            v.push(pid);
        }
    }
    v
}

/// The pid of MPI rank `rank` among mpirun's children.
fn rank_pid(mpirun: &Child, rank: u32) -> Option<u32> {
    children(mpirun.id()).into_iter().find(|pid| {
        std::fs::read(format!("/proc/{pid}/environ"))
            .map(|env| env.split(|b| *b == 0).any(|kv| kv == format!("OMPI_COMM_WORLD_RANK={rank}").as_bytes()))
            .unwrap_or(false)
    })
}

/// Wait until `dir` holds a checkpoint and its first stage file, with `child` still running.
fn wait_for_first_stage(child: &mut Child, dir: &Path, limit: Duration) {
    let deadline = Instant::now() + limit;
    while !(dir.join("checkpoint.bin").exists() && dir.join("stages/stage_001.csv").exists()) {
        assert!(child.try_wait().unwrap().is_none(), "the run ended before its first stage was checkpointed");
        assert!(Instant::now() < deadline, "no checkpoint appeared");
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(child.try_wait().unwrap().is_none(), "the run had finished before it could be interrupted");
}

#[test]
fn a_dying_rank_leaves_a_checkpoint_that_resumes_under_any_rank_count() {
    let dir = tempdir();
    let d = dir.path();
    write_slow_problem(d, 12_000);
    let t0 = Instant::now();
    assert_ok(&run_in(d, &["run", "slow.toml", "--out", "ref", "-q"]));
    let limit = t0.elapsed() * 10 + Duration::from_secs(60);
    let ref_stages = std::fs::read_dir(d.join("ref/stages")).unwrap().count();

    // Three ranks; rank 2 is killed after the first stage.
    let mut job = mpirun(3, d, &["run", "slow.toml", "--out", "cut", "-q"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_first_stage(&mut job, &d.join("cut"), limit);
    let worker = rank_pid(&job, 2).expect("rank 2 is a child of mpirun");
    // SAFETY: sending SIGKILL to a process this test started (through mpirun).
    assert_eq!(unsafe { libc::kill(worker as i32, libc::SIGKILL) }, 0);
    let out = job.wait_with_output().unwrap();
    let err = stderr(&out);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("an MPI rank died") && err.contains("--resume"), "{err}");
    assert!(!d.join("cut/summary.json").exists(), "the interrupted run wrote a summary");
    let cut_stages = std::fs::read_dir(d.join("cut/stages")).unwrap().count();
    assert!(cut_stages < ref_stages, "interrupted after {cut_stages} of {ref_stages} stage files");
    // ... and resumes on threads alone.
    let o = run_in(d, &["run", "slow.toml", "--out", "cut", "--resume"]);
    assert_ok(&o);
    assert!(stderr(&o).contains("resumed from the checkpoint"), "{}", stderr(&o));
    assert_same_run(&d.join("ref"), &d.join("cut"));

    // A threads-only run killed after its first stage resumes under two ranks.
    let mut alone = pisces()
        .current_dir(d)
        .args(["run", "slow.toml", "--out", "cut2", "-q"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for_first_stage(&mut alone, &d.join("cut2"), limit);
    alone.kill().unwrap();
    assert!(!alone.wait().unwrap().success());
    let o = mpirun_out(2, d, &["run", "slow.toml", "--out", "cut2", "--resume"]);
    assert_ok(&o);
    assert!(stderr(&o).contains("resumed from the checkpoint"), "{}", stderr(&o));
    assert_same_run(&d.join("ref"), &d.join("cut2"));
}

#[test]
fn bad_input_under_mpirun_exits_2_and_stops_every_rank() {
    let dir = tempdir();
    let d = dir.path();
    std::fs::write(d.join("typo.toml"), "[modle]\ntype = \"x\"\n").unwrap();
    let t0 = Instant::now();
    let o = mpirun_out(3, d, &["run", "typo.toml", "--out", "r"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("modle"), "{}", stderr(&o));
    assert!(!d.join("r").exists(), "bad input left a run directory");
    let o = mpirun_out(2, d, &["--help"]);
    assert_ok(&o);
    assert_eq!(stdout(&o).matches("Usage:").count(), 1, "only rank 0 prints: {}", stdout(&o));
    let o = mpirun_out(2, d, &["run", "--no-such-option"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(t0.elapsed() < Duration::from_secs(120), "the workers did not stop promptly");
}
