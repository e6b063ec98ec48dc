//! Data-parallel training on c10d (Gloo over loopback), the way torchrun runs pdcast.
//!
//! - 2 ranks × batch 1 give the per-step losses and the final weights of 1 rank × batch 2
//!   (6 steps, synchronised BatchNorm, so the two runs compute the same function);
//! - resume under 2 ranks (through torchrun itself) is exact, and a 2-rank checkpoint resumes
//!   on 1 rank with the same global batch;
//! - a killed rank, and a hanging one, stop the other with an `error:` naming it within the
//!   timeout; a port in use is a clear error.
//!
//! The config is the smoke PDCast (every module, full-width decoders, narrow Swin) with:
//! - no noise drawn from torch's generator, which each rank seeds on its own: stochastic depth
//!   off, and auto-masking off (its tie-breaking noise is such a draw; without the noise the
//!   identity and warped losses tie wherever the warp is the identity, and rounding would decide
//!   those ties differently in the two runs);
//! - the photometric and smoothness terms only: means over a fixed number of pixels per sample,
//!   so the mean of two ranks' batch-1 losses is the batch-2 loss (the panoptic terms normalise
//!   by batch-dependent counts, valid, thing or mined pixels, where DDP's mean of per-rank losses
//!   is not the global batch's loss).
//!
//! Two single-process runs that differ only in the thread count (the order of float sums) part
//! by 6e-5 (relative L2 of all weights) after 6 steps of this model: the floor any 1e-5
//! comparison has to get under. Two more choices bring it to 7e-7:
//! - Adam's ε is 1e-3: with ε = 1e-8 the first update is ±lr for any non-zero gradient, so a
//!   gradient that is zero up to rounding moves its weight by ±lr, with a sign that the
//!   summation order picks;
//! - PoseNet is frozen (`train.freeze`, which also checks that frozen parameters are skipped):
//!   at random initialisation its BatchNorm biases amplify rounding about 5× per step.
mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};
use tch::Tensor;

fn sets(data: &Path, batch: usize, steps: u64) -> Vec<String> {
    [
        format!("data.root={}", data.display()),
        format!("data.batch_size={batch}"),
        format!("train.steps={steps}"),
        "threads=1".into(),
        "data.workers=1".into(),
        "model.encoder.drop_path_rate=0".into(),
        "train.sync_batchnorm=true".into(),
        "train.checkpoint_every=3".into(),
        "train.keep_last=4".into(),
        "train.image_every=0".into(),
        "train.log_every=1".into(),
        "loss.weights.sem=0".into(),
        "loss.weights.center=0".into(),
        "loss.weights.offset=0".into(),
        "loss.photometric.automask=false".into(),
        "optim.eps=1e-3".into(),
        "train.freeze=[pose]".into(),
        "train.distributed.timeout_s=60".into(),
    ]
    .into()
}

fn train_args(run: &Path, sets: &[String], extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = vec![
        "train".into(),
        "--config".into(),
        repo("configs/smoke.yaml").display().to_string(),
        "--run-dir".into(),
        run.display().to_string(),
    ];
    for s in sets {
        a.push("--set".into());
        a.push(s.clone());
    }
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// One rank of a `world`-rank job, with the variables torchrun sets.
fn spawn_rank(rank: usize, world: usize, port: u16, args: &[String]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_pdcast"))
        .args(args)
        .env("RANK", rank.to_string())
        .env("LOCAL_RANK", rank.to_string())
        .env("WORLD_SIZE", world.to_string())
        .env("LOCAL_WORLD_SIZE", world.to_string())
        .env("MASTER_ADDR", "127.0.0.1")
        .env("MASTER_PORT", port.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawning a rank")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn ok(o: Output) -> String {
    assert!(o.status.success(), "{}", text(&o));
    text(&o)
}

/// Two ranks to the end; both must succeed.
fn two_ranks(args: &[String]) -> String {
    let port = free_port();
    let kids: Vec<Child> = (0..2).map(|r| spawn_rank(r, 2, port, args)).collect();
    kids.into_iter()
        .map(|c| ok(c.wait_with_output().unwrap()))
        .collect::<Vec<_>>()
        .join("\n")
}

fn losses(run: &Path) -> Vec<(f64, f64)> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let j: serde_json::Value = serde_json::from_str(l).unwrap();
            (
                j["loss"].as_f64().unwrap(),
                j["loss_photo"].as_f64().unwrap(),
            )
        })
        .collect()
}

fn weights(ckpt: &Path) -> Vec<(String, Tensor)> {
    let mut v: Vec<(String, Tensor)> = Tensor::read_safetensors(ckpt)
        .unwrap()
        .into_iter()
        .filter(|(n, _)| n.starts_with("model."))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// The relative L2 difference of all model weights, and the largest element-wise difference
/// (relative to the largest weight of the model) with its tensor.
fn weight_gap(a: &Path, b: &Path) -> (f64, f64, String) {
    let (wa, wb) = (weights(a), weights(b));
    assert_eq!(wa.len(), wb.len());
    assert!(wa.len() > 100, "{} tensors", wa.len());
    let (mut num, mut den, mut scale) = (0.0, 0.0, 0.0f64);
    let mut worst = (0.0, String::new());
    for ((na, ta), (nb, tb)) in wa.iter().zip(&wb) {
        assert_eq!(na, nb);
        let ta = ta.to_kind(tch::Kind::Double);
        let d = &ta - tb.to_kind(tch::Kind::Double);
        num += (&d * &d).sum(tch::Kind::Double).double_value(&[]);
        den += (&ta * &ta).sum(tch::Kind::Double).double_value(&[]);
        scale = scale.max(ta.abs().max().double_value(&[]));
        let m = d.abs().max().double_value(&[]);
        if m > worst.0 {
            worst = (m, na.clone());
        }
    }
    ((num / den).sqrt(), worst.0 / scale, worst.1)
}

/// The tolerance of every 1-vs-N-ranks comparison: 14× the floor of 7e-7 above (two
/// single-process runs at 1 and 2 threads; `make test-isa` measures the capped instruction set
/// against it, docs/benchmarks.md).
const TOL: f64 = 1e-5;
const FLOOR: f64 = 7e-7;

fn assert_close(a: &Path, b: &Path, what: &str) {
    let (l2, elem, name) = weight_gap(a, b);
    measured(
        &format!("distributed/{what}: weights rel L2"),
        l2,
        FLOOR,
        TOL,
    );
    measured(
        &format!("distributed/{what}: weights max elem"),
        elem,
        FLOOR,
        TOL,
    );
    assert!(
        l2 <= TOL && elem <= TOL,
        "{what}: weights differ by {l2:e} (relative L2), {elem:e} at most (in {name})"
    );
}

fn ckpt(run: &Path, step: u64) -> PathBuf {
    run.join(format!("step-{step:08}.safetensors"))
}

fn torchrun() -> PathBuf {
    python().parent().unwrap().join("torchrun")
}

#[test]
fn two_ranks_equal_one_rank_of_twice_the_batch_and_resume_exactly() {
    let data = smoke_data();
    let dir = tmpdir("dist");
    // the reference: one process, batch 2
    let one = dir.join("one");
    ok(pdcast(
        &train_args(&one, &sets(&data, 2, 6), &[])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    ));
    // two ranks of batch 1
    let two = dir.join("two");
    let log = two_ranks(&train_args(&two, &sets(&data, 1, 6), &[]));
    assert!(log.contains("× 2 ranks (global batch 2)"), "{log}");
    let (l1, l2) = (losses(&one), losses(&two));
    assert_eq!((l1.len(), l2.len()), (6, 6));
    for (k, (a, b)) in l1.iter().zip(&l2).enumerate() {
        for (x, y) in [(a.0, b.0), (a.1, b.1)] {
            let rel = (x - y).abs() / x.abs();
            measured(
                "distributed/losses 1 × batch 2 vs 2 × batch 1",
                rel,
                FLOOR,
                TOL,
            );
            assert!(
                rel <= TOL,
                "step {}: loss {x} (1 × batch 2) vs {y} (2 × batch 1)",
                k + 1
            );
        }
    }
    assert_close(
        &ckpt(&one, 6),
        &ckpt(&two, 6),
        "1 × batch 2 against 2 × batch 1",
    );
    // rank 0 alone wrote the run directory: one metrics line per step, one set of checkpoints
    assert!(two.join("config.yaml").is_file() && two.join("tb").is_dir());

    // resume under 2 ranks, through torchrun itself (its agent hosts the store): stop at step
    // 3, continue to 6; the weights equal the uninterrupted 2-rank run's
    let resumed = dir.join("resumed");
    two_ranks(&train_args(
        &resumed,
        &sets(&data, 1, 6),
        &["--stop-at-step", "3"],
    ));
    assert!(ckpt(&resumed, 3).is_file() && !ckpt(&resumed, 6).exists());
    let mut args = vec![
        "--standalone".to_string(),
        "--nproc-per-node".into(),
        "2".into(),
        "--no-python".into(),
        env!("CARGO_BIN_EXE_pdcast").into(),
    ];
    args.extend(train_args(
        &resumed,
        &sets(&data, 1, 6),
        &["--resume", "auto"],
    ));
    let out = Command::new(torchrun()).args(&args).output().unwrap();
    let log = ok(out);
    assert!(
        log.contains("resuming from") && log.contains("(step 3)"),
        "{log}"
    );
    let (gap, _, name) = weight_gap(&ckpt(&two, 6), &ckpt(&resumed, 6));
    assert!(
        gap == 0.0,
        "resumed 2-rank run differs by {gap:e} (in {name})"
    );
    assert_eq!(losses(&resumed), l2);

    // the 2-rank checkpoint of step 3 resumes on 1 rank of batch 2 (same global batch)
    let moved = dir.join("moved");
    std::fs::create_dir_all(&moved).unwrap();
    std::fs::copy(ckpt(&resumed, 3), ckpt(&moved, 3)).unwrap();
    ok(pdcast(
        &train_args(&moved, &sets(&data, 2, 6), &["--resume", "auto"])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    ));
    assert_close(
        &ckpt(&one, 6),
        &ckpt(&moved, 6),
        "a 2-rank checkpoint resumed on 1 rank",
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Rank 0 of a 2-rank job whose rank 1 is killed (or stopped) once training runs: rank 0 must
/// stop with an error naming rank 1 within the timeout.
fn survivor_after(dir: &Path, signal: i32, timeout_s: u64) -> (String, Duration) {
    let data = smoke_data();
    let mut s = sets(&data, 1, 200);
    s.push(format!("train.distributed.timeout_s={timeout_s}"));
    let run = dir.join(format!("signal-{signal}"));
    let args = train_args(&run, &s, &[]);
    let port = free_port();
    let rank0 = spawn_rank(0, 2, port, &args);
    let mut rank1 = spawn_rank(1, 2, port, &args);
    // wait for two finished steps (rank 0's metrics.jsonl)
    let t0 = Instant::now();
    while std::fs::read_to_string(run.join("metrics.jsonl")).map_or(0, |s| s.lines().count()) < 2 {
        assert!(
            t0.elapsed() < Duration::from_secs(300),
            "training did not start"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    unsafe { libc::kill(rank1.id() as i32, signal) };
    let t1 = Instant::now();
    let out = rank0.wait_with_output().unwrap();
    let took = t1.elapsed();
    let _ = rank1.kill();
    let _ = rank1.wait();
    assert!(!out.status.success());
    (text(&out), took)
}

#[test]
fn a_dead_or_hanging_rank_stops_the_other_with_an_error_naming_it() {
    let dir = tmpdir("dist-fail");
    let (log, took) = survivor_after(&dir, libc::SIGKILL, 60);
    assert!(
        log.contains("error:") && log.contains("rank 1 stopped answering"),
        "{log}"
    );
    assert!(took < Duration::from_secs(60), "took {took:?}");
    let (log, took) = survivor_after(&dir, libc::SIGSTOP, 15);
    assert!(
        log.contains("error:") && log.contains("rank 1 stopped answering"),
        "{log}"
    );
    assert!(took < Duration::from_secs(15 + 10), "took {took:?}");
    // a port already in use: rank 0 cannot host the store
    let busy = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = busy.local_addr().unwrap().port();
    let data = smoke_data();
    let mut s = sets(&data, 1, 2);
    s.push("train.distributed.timeout_s=5".into());
    let out = spawn_rank(0, 2, port, &train_args(&dir.join("busy"), &s, &[]))
        .wait_with_output()
        .unwrap();
    let log = text(&out);
    assert_eq!(out.status.code(), Some(2), "{log}");
    assert!(
        log.contains("error:") && log.contains("port") && log.contains(&port.to_string()),
        "{log}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The ranks of one job that were started differently stop before the first step, every one
/// with an `error:` that names the ranks and what differs: 3 ranks training 3 different sets
/// of parameters (of 3 different sizes, whose mean is the middle one: a count-only check
/// passed them), and 2 ranks resumed from checkpoints of different steps.
#[test]
fn ranks_that_disagree_stop_before_the_first_step() {
    let dir = tmpdir("dist-agree");
    let data = smoke_data();
    let run_all = |world: usize, args: &[Vec<String>]| -> Vec<(Option<i32>, String)> {
        let port = free_port();
        let kids: Vec<Child> = (0..world)
            .map(|r| spawn_rank(r, world, port, &args[r]))
            .collect();
        kids.into_iter()
            .map(|c| {
                let o = c.wait_with_output().unwrap();
                (o.status.code(), text(&o))
            })
            .collect()
    };
    // rank 1 also trains PoseNet, rank 2 also freezes the patch embedding
    let freeze = ["[pose]", "[]", "[pose,encoder.patch_embed]"];
    let args: Vec<Vec<String>> = freeze
        .iter()
        .map(|f| {
            let mut s = sets(&data, 1, 2);
            s.push(format!("train.freeze={f}"));
            train_args(&dir.join("freeze"), &s, &[])
        })
        .collect();
    for (r, (code, log)) in run_all(3, &args).into_iter().enumerate() {
        assert_eq!(code, Some(2), "rank {r}: {log}");
        assert!(
            log.contains("error:")
                && log.contains("disagree before the first step")
                && log.contains("trainable parameters")
                && log.contains("not on rank 0, 2")
                && log.contains("`encoder.patch_embed"),
            "rank {r}: {log}"
        );
        assert!(!log.contains("step 1/"), "rank {r} trained: {log}");
    }
    // checkpoints of steps 1 and 2, then rank 0 resumes step 2 and rank 1 step 1
    let base = dir.join("base");
    let mut s = sets(&data, 2, 2);
    s.push("train.checkpoint_every=1".into());
    ok(pdcast(
        &train_args(&base, &s, &[])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    ));
    let resumed: Vec<Vec<String>> = [2u64, 1]
        .iter()
        .map(|&k| {
            let c = ckpt(&base, k).display().to_string();
            train_args(&dir.join("resumed"), &sets(&data, 1, 4), &["--resume", &c])
        })
        .collect();
    for (r, (code, log)) in run_all(2, &resumed).into_iter().enumerate() {
        assert_eq!(code, Some(2), "rank {r}: {log}");
        assert!(
            log.contains("resumed step: rank 0 2, rank 1 1") && log.contains("optimiser state"),
            "rank {r}: {log}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
