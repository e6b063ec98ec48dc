//! PyTorch's distributed engine (c10d) from Rust: the torchrun environment, and a process group
//! (a TCPStore rendezvous, Gloo, NCCL for CUDA tensors where built in) reached through the C++
//! shim `csrc/dist_shim.cpp`. Every call returns the shim's C++ exception as an error; none aborts.
//!
//! The data-parallel semantics built on it (what is broadcast, averaged and written by whom) are
//! in [`super::ddp`]; the user-facing description is docs/config.md, "Distributed training".
use anyhow::{anyhow, bail, Context, Result};
use std::ffi::{CStr, CString};
use std::os::raw::{c_char, c_int, c_void};
use std::time::{Duration, Instant};
use tch::Tensor;

extern "C" {
    fn pdc_dist_has_nccl() -> c_int;
    #[allow(clippy::too_many_arguments)]
    fn pdc_dist_init(
        addr: *const c_char,
        port: u16,
        rank: c_int,
        world: c_int,
        timeout_ms: i64,
        is_server: c_int,
        prefix: *const c_char,
        want_nccl: c_int,
        out: *mut *mut c_void,
        err: *mut c_char,
        errlen: usize,
    ) -> c_int;
    fn pdc_dist_free(group: *mut c_void);
    fn pdc_dist_allreduce_sum(
        group: *mut c_void,
        t: *mut c_void,
        err: *mut c_char,
        n: usize,
    ) -> c_int;
    fn pdc_dist_broadcast(
        group: *mut c_void,
        t: *mut c_void,
        root: c_int,
        err: *mut c_char,
        n: usize,
    ) -> c_int;
    fn pdc_dist_barrier(group: *mut c_void, err: *mut c_char, n: usize) -> c_int;
    fn pdc_dist_allreduce_autograd(
        group: *mut c_void,
        t: *mut c_void,
        out: *mut *mut c_void,
        err: *mut c_char,
        n: usize,
    ) -> c_int;
    fn pdc_dist_store_set(
        group: *mut c_void,
        key: *const c_char,
        value: *const c_char,
        err: *mut c_char,
        n: usize,
    ) -> c_int;
    fn pdc_dist_store_try_get(
        group: *mut c_void,
        key: *const c_char,
        value: *mut c_char,
        len: usize,
        found: *mut c_int,
        err: *mut c_char,
        n: usize,
    ) -> c_int;
}

/// Whether this build can use NCCL for CUDA tensors (else Gloo carries them too).
pub fn has_nccl() -> bool {
    unsafe { pdc_dist_has_nccl() != 0 }
}

/// The worker's place in the job, as torchrun (or any launcher) sets it in the environment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DistEnv {
    pub rank: usize,
    pub world: usize,
    /// the rank on this machine: picks the CUDA device
    pub local_rank: usize,
    /// processes on this machine (splits the CPU threads)
    pub local_world: usize,
    pub addr: String,
    pub port: u16,
    /// torchrun's agent already hosts the TCPStore at addr:port (TORCHELASTIC_USE_AGENT_STORE):
    /// every rank connects as a client, as torch.distributed does
    pub agent_store: bool,
    /// torchrun's restart count, so that a restarted job's keys do not meet the old ones
    pub restart: u64,
}

impl DistEnv {
    /// None when WORLD_SIZE is unset, or 1 (a plain single-process run: nothing changes) unless
    /// `single_rank` asks for a group of one (`train.distributed.single_rank`).
    pub fn from_env(single_rank: bool) -> Result<Option<Self>> {
        Self::from_lookup(|k| std::env::var(k).ok(), single_rank)
    }

    pub fn from_lookup(
        get: impl Fn(&str) -> Option<String>,
        single_rank: bool,
    ) -> Result<Option<Self>> {
        let Some(world) = get("WORLD_SIZE") else {
            return Ok(None);
        };
        let num = |key: &str, v: &str| -> Result<usize> {
            v.trim().parse().map_err(|_| {
                anyhow!("environment variable {key}={v:?} is not a non-negative integer")
            })
        };
        let world = num("WORLD_SIZE", &world)?;
        if world == 0 {
            bail!("environment variable WORLD_SIZE=0: a job needs at least one process");
        }
        if world == 1 && !single_rank {
            return Ok(None);
        }
        let need = |key: &str| -> Result<String> {
            get(key).ok_or_else(|| {
                anyhow!("WORLD_SIZE={world} but environment variable {key} is not set (launch with torchrun, or set RANK, LOCAL_RANK, MASTER_ADDR and MASTER_PORT)")
            })
        };
        let rank = num("RANK", &need("RANK")?)?;
        if rank >= world {
            bail!("environment variable RANK={rank} is not below WORLD_SIZE={world}");
        }
        let local_rank = match get("LOCAL_RANK") {
            Some(v) => num("LOCAL_RANK", &v)?,
            None => rank,
        };
        let local_world = match get("LOCAL_WORLD_SIZE") {
            Some(v) => num("LOCAL_WORLD_SIZE", &v)?.max(1),
            None => world,
        };
        let addr = need("MASTER_ADDR")?;
        let port_s = need("MASTER_PORT")?;
        let port: u16 = port_s.trim().parse().map_err(|_| {
            anyhow!("environment variable MASTER_PORT={port_s:?} is not a port number (0-65535)")
        })?;
        let restart = match get("TORCHELASTIC_RESTART_COUNT") {
            Some(v) => num("TORCHELASTIC_RESTART_COUNT", &v)? as u64,
            None => 0,
        };
        Ok(Some(Self {
            rank,
            world,
            local_rank,
            local_world,
            addr,
            port,
            agent_store: get("TORCHELASTIC_USE_AGENT_STORE").as_deref() == Some("True"),
            restart,
        }))
    }
}

const ERR_LEN: usize = 4096;

/// Call a shim function that reports failure as (non-zero, message).
fn call(what: &str, f: impl FnOnce(*mut c_char, usize) -> c_int) -> Result<()> {
    let mut buf = vec![0 as c_char; ERR_LEN];
    if f(buf.as_mut_ptr(), ERR_LEN) == 0 {
        return Ok(());
    }
    let msg = unsafe { CStr::from_ptr(buf.as_ptr()) }
        .to_string_lossy()
        .trim()
        .to_string();
    bail!("{what}: {msg}")
}

fn cstr(s: &str) -> Result<CString> {
    CString::new(s).with_context(|| format!("{s:?} contains a NUL byte"))
}

/// A c10d process group of `world` ranks (one per process), and the store it met through.
pub struct ProcessGroup {
    ptr: *mut c_void,
    pub rank: usize,
    pub world: usize,
    /// picks the CUDA device of this rank
    pub local_rank: usize,
    pub timeout: Duration,
    /// whether the store lives in rank 0 (it dies with it) rather than in torchrun's agent
    pub store_on_rank0: bool,
    /// a collective failed ([`ProcessGroup::explain_failure`]): the group is left undestroyed
    failed: std::sync::atomic::AtomicBool,
}

// The shim's group is used from one thread at a time (the trainer's); c10d's backends are
// themselves thread-safe for issuing collectives.
unsafe impl Send for ProcessGroup {}
unsafe impl Sync for ProcessGroup {}

impl ProcessGroup {
    /// Meet the other ranks through the TCPStore at MASTER_ADDR:MASTER_PORT (hosted by rank 0
    /// unless torchrun's agent hosts it) and create the process group; fails after `timeout`.
    pub fn init(env: &DistEnv, timeout: Duration, nccl: bool) -> Result<Self> {
        let addr = cstr(&env.addr)?;
        let prefix = cstr(&format!("pdcast/{}", env.restart))?;
        let is_server = env.rank == 0 && !env.agent_store;
        let mut ptr = std::ptr::null_mut();
        let what = if is_server {
            format!(
                "rank 0: hosting the rendezvous store on {}:{} (is the port in use?) and meeting the other {} rank(s)",
                env.addr,
                env.port,
                env.world - 1
            )
        } else {
            format!(
                "rank {}: meeting the other ranks through the store at {}:{}",
                env.rank, env.addr, env.port
            )
        };
        call(&what, |e, n| unsafe {
            pdc_dist_init(
                addr.as_ptr(),
                env.port,
                env.rank as c_int,
                env.world as c_int,
                timeout.as_millis() as i64,
                is_server as c_int,
                prefix.as_ptr(),
                nccl as c_int,
                &mut ptr,
                e,
                n,
            )
        })?;
        Ok(Self {
            ptr,
            rank: env.rank,
            world: env.world,
            local_rank: env.local_rank,
            timeout,
            store_on_rank0: !env.agent_store,
            failed: Default::default(),
        })
    }

    /// In place: `t` becomes the sum of `t` over the ranks (`t` contiguous, same shape everywhere).
    pub fn all_reduce_sum(&self, t: &Tensor) -> Result<()> {
        call("all-reduce", |e, n| unsafe {
            pdc_dist_allreduce_sum(self.ptr, t.as_ptr() as *mut c_void, e, n)
        })
    }

    /// In place: `t` becomes rank `root`'s `t`.
    pub fn broadcast(&self, t: &Tensor, root: usize) -> Result<()> {
        call("broadcast", |e, n| unsafe {
            pdc_dist_broadcast(self.ptr, t.as_ptr() as *mut c_void, root as c_int, e, n)
        })
    }

    pub fn barrier(&self) -> Result<()> {
        call("barrier", |e, n| unsafe {
            pdc_dist_barrier(self.ptr, e, n)
        })
    }

    /// The sum over ranks of `t`, differentiable: its backward sums the gradients over ranks.
    pub fn all_reduce_autograd(&self, t: &Tensor) -> Result<Tensor> {
        let mut out = std::ptr::null_mut();
        call("all-reduce (autograd)", |e, n| unsafe {
            pdc_dist_allreduce_autograd(self.ptr, t.as_ptr() as *mut c_void, &mut out, e, n)
        })?;
        Ok(unsafe { Tensor::from_ptr(out as *mut torch_sys::C_tensor) })
    }

    pub fn store_set(&self, key: &str, value: &str) -> Result<()> {
        let (k, v) = (cstr(key)?, cstr(value)?);
        call("store set", |e, n| unsafe {
            pdc_dist_store_set(self.ptr, k.as_ptr(), v.as_ptr(), e, n)
        })
    }

    /// The value of `key`, None when it is not set (does not wait).
    pub fn store_try_get(&self, key: &str) -> Result<Option<String>> {
        let k = cstr(key)?;
        let mut val = vec![0 as c_char; 256];
        let mut found: c_int = 0;
        call("store get", |e, n| unsafe {
            pdc_dist_store_try_get(
                self.ptr,
                k.as_ptr(),
                val.as_mut_ptr(),
                val.len(),
                &mut found,
                e,
                n,
            )
        })?;
        Ok((found != 0).then(|| {
            unsafe { CStr::from_ptr(val.as_ptr()) }
                .to_string_lossy()
                .into_owned()
        }))
    }

    /// The error of a failed collective at `step`, with the ranks that are gone named: every
    /// surviving rank posts `failed/<rank>` and waits a few seconds for the others' posts; the
    /// ranks that do not post died or hang. When the store itself is unreachable, the rank that
    /// hosts it (rank 0) is the one gone.
    pub fn explain_failure(&self, step: u64, err: anyhow::Error) -> anyhow::Error {
        self.failed
            .store(true, std::sync::atomic::Ordering::Relaxed);
        let me = self.rank;
        let key = |r: usize| format!("failed/{step}/{r}");
        let timeout = self.timeout.as_secs_f64();
        if let Err(e) = self.store_set(&key(me), "1") {
            let host = if self.store_on_rank0 {
                "rank 0, which hosts the rendezvous store, died or is unreachable"
            } else {
                "torchrun's agent store is unreachable"
            };
            return anyhow!(
                "rank {me}: step {}: {host} ({e}); stopping (first error: {err:#})",
                step + 1
            );
        }
        let grace = Duration::from_secs_f64((0.1 * timeout).clamp(0.5, 5.0));
        let t0 = Instant::now();
        let mut gone: Vec<usize> = (0..self.world).filter(|&r| r != me).collect();
        while !gone.is_empty() && t0.elapsed() < grace {
            gone.retain(|&r| !matches!(self.store_try_get(&key(r)), Ok(Some(_))));
            if !gone.is_empty() {
                std::thread::sleep(Duration::from_millis(100));
            }
        }
        let who = if gone.is_empty() {
            "every rank saw the same failure".to_string()
        } else {
            let names: Vec<String> = gone.iter().map(|r| format!("rank {r}")).collect();
            format!(
                "{} stopped answering (died, or hangs beyond the {timeout:.0} s timeout)",
                names.join(", ")
            )
        };
        anyhow!("rank {me}: step {}: {who}; stopping: {err:#}", step + 1)
    }
}

impl std::fmt::Debug for ProcessGroup {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ProcessGroup(rank {} of {})", self.rank, self.world)
    }
}

impl Drop for ProcessGroup {
    /// A group whose collective failed is not destroyed: a backend's destructor may wait for
    /// the dead peer (NCCL's communicator teardown does); the process is ending with its error.
    fn drop(&mut self) {
        if !self.failed.load(std::sync::atomic::Ordering::Relaxed) {
            unsafe { pdc_dist_free(self.ptr) }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(vars: &[(&str, &str)]) -> Result<Option<DistEnv>> {
        let m: std::collections::HashMap<String, String> = vars
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        DistEnv::from_lookup(|k| m.get(k).cloned(), false)
    }

    #[test]
    fn torchrun_environment() {
        assert_eq!(env(&[]).unwrap(), None);
        assert_eq!(env(&[("WORLD_SIZE", "1"), ("RANK", "0")]).unwrap(), None);
        let e = env(&[
            ("WORLD_SIZE", "4"),
            ("RANK", "3"),
            ("LOCAL_RANK", "1"),
            ("LOCAL_WORLD_SIZE", "2"),
            ("MASTER_ADDR", "10.0.0.1"),
            ("MASTER_PORT", "29500"),
            ("TORCHELASTIC_USE_AGENT_STORE", "True"),
            ("TORCHELASTIC_RESTART_COUNT", "2"),
        ])
        .unwrap()
        .unwrap();
        assert_eq!((e.rank, e.world, e.local_rank, e.local_world), (3, 4, 1, 2));
        assert_eq!(
            (e.addr.as_str(), e.port, e.agent_store, e.restart),
            ("10.0.0.1", 29500, true, 2)
        );
        let msg = |v: &[(&str, &str)]| format!("{:#}", env(v).unwrap_err());
        assert!(
            msg(&[("WORLD_SIZE", "2"), ("RANK", "0"), ("MASTER_PORT", "1")])
                .contains("MASTER_ADDR")
        );
        assert!(msg(&[("WORLD_SIZE", "two")]).contains("WORLD_SIZE"));
        assert!(msg(&[("WORLD_SIZE", "2"), ("RANK", "2")]).contains("RANK=2"));
        let bad_port = [
            ("WORLD_SIZE", "2"),
            ("RANK", "0"),
            ("MASTER_ADDR", "x"),
            ("MASTER_PORT", "70000"),
        ];
        assert!(msg(&bad_port).contains("MASTER_PORT"));
    }
}
