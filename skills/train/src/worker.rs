//! Rollouts on several processes of this machine ([`ProcessRollout`]): each child is
//! `dribble-train --worker FIRST:COUNT`, which builds worlds `FIRST..FIRST+COUNT` of the same
//! configuration (each world seeded by its global index, so the split changes nothing) and
//! serves them over its stdin and stdout. The parent writes every child's actions before it
//! reads any answer, so the children step at the same time.
//!
//! The protocol, little-endian, one request at a time: `O` → the actor then the critic
//! observations (f32); `S` + actions (f32) → rewards (f32), episode ends (u8), timeouts (u8);
//! `E` → one JSON line of the finished episodes' [`EpisodeStats`]. On start the child writes one
//! JSON line of its sizes; it exits at the end of its stdin.
//!
//! Beyond one machine the same [`Rollout`] seam takes an existing engine, not new networking:
//! Ray actors each owning a worker process (the parent's requests as actor calls), or Slurm
//! array jobs for independent seeds and evaluation shards (`dribble-rt eval --shard`).

use crate::rollout::{EpisodeStats, Rollout, StepBatch};
use serde::{Deserialize, Serialize};
use std::cell::RefCell;
use std::io::{BufRead, BufReader, BufWriter, Read, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

/// A child's sizes, its first line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct WorkerSizes {
    /// Worlds it steps.
    pub worlds: usize,
    /// Actor observation length.
    pub actor_len: usize,
    /// Critic observation length.
    pub critic_len: usize,
    /// Action length.
    pub action_len: usize,
}

/// Serve `env` on `input` / `output` until `input` ends (the child's side).
pub fn serve<R: Rollout>(
    mut env: R,
    input: &mut impl Read,
    output: &mut impl Write,
) -> std::io::Result<()> {
    let sizes = WorkerSizes {
        worlds: env.worlds(),
        actor_len: env.actor_obs_len(),
        critic_len: env.critic_obs_len(),
        action_len: env.action_len(),
    };
    writeln!(output, "{}", serde_json::to_string(&sizes)?)?;
    output.flush()?;
    let w = sizes.worlds;
    let mut actor = vec![0.0f32; w * sizes.actor_len];
    let mut critic = vec![0.0f32; w * sizes.critic_len];
    let mut actions = vec![0.0f32; w * sizes.action_len];
    let mut batch = StepBatch::new(w);
    let mut op = [0u8];
    loop {
        match input.read_exact(&mut op) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(()),
            Err(e) => return Err(e),
        }
        match op[0] {
            b'O' => {
                env.observe(&mut actor, &mut critic);
                write_f32(output, &actor)?;
                write_f32(output, &critic)?;
            }
            b'S' => {
                read_f32(input, &mut actions)?;
                env.step(&actions, &mut batch);
                write_f32(output, &batch.rewards)?;
                output.write_all(&batch.dones.iter().map(|&d| u8::from(d)).collect::<Vec<_>>())?;
                output.write_all(
                    &batch
                        .timeouts
                        .iter()
                        .map(|&t| u8::from(t))
                        .collect::<Vec<_>>(),
                )?;
            }
            b'E' => {
                writeln!(
                    output,
                    "{}",
                    serde_json::to_string(&env.take_episode_stats())?
                )?;
            }
            other => {
                return Err(std::io::Error::other(format!(
                    "worker: unknown request byte {other:#04x}"
                )));
            }
        }
        output.flush()?;
    }
}

fn write_f32(out: &mut impl Write, values: &[f32]) -> std::io::Result<()> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    out.write_all(&bytes)
}

fn read_f32(input: &mut impl Read, values: &mut [f32]) -> std::io::Result<()> {
    let mut bytes = vec![0u8; values.len() * 4];
    input.read_exact(&mut bytes)?;
    for (v, b) in values.iter_mut().zip(bytes.chunks_exact(4)) {
        *v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    }
    Ok(())
}

/// One child process.
struct Worker {
    child: Child,
    stdin: BufWriter<ChildStdin>,
    stdout: BufReader<ChildStdout>,
    sizes: WorkerSizes,
}

impl Worker {
    fn request(&mut self, op: u8, payload: &[f32]) -> std::io::Result<()> {
        self.stdin.write_all(&[op])?;
        write_f32(&mut self.stdin, payload)?;
        self.stdin.flush()
    }
}

/// Worlds stepped by child processes, as one [`Rollout`]. A child that fails (or dies) ends the
/// run with its error: the PPO loop has no partial batch to go on with.
pub struct ProcessRollout {
    /// In a cell because [`Rollout::observe`] takes `&self` and a pipe is read through `&mut`.
    workers: RefCell<Vec<Worker>>,
    sizes: WorkerSizes,
}

impl ProcessRollout {
    /// `processes` children of `exe` (this binary) on `config`, splitting `worlds` between them
    /// as evenly as possible; `extra_args` (the command line's overrides) are passed on.
    pub fn spawn(
        exe: &Path,
        config: &Path,
        worlds: usize,
        processes: usize,
        extra_args: &[String],
    ) -> std::io::Result<Self> {
        let processes = processes.clamp(1, worlds.max(1));
        let mut workers = Vec::with_capacity(processes);
        let mut first = 0;
        for k in 0..processes {
            let count = worlds / processes + usize::from(k < worlds % processes);
            let mut child = Command::new(exe)
                .arg("--config")
                .arg(config)
                .arg("--worker")
                .arg(format!("{first}:{count}"))
                .args(extra_args)
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .stderr(Stdio::inherit())
                .spawn()?;
            let stdin = BufWriter::new(child.stdin.take().expect("piped"));
            let mut stdout = BufReader::new(child.stdout.take().expect("piped"));
            let mut line = String::new();
            stdout.read_line(&mut line)?;
            let sizes: WorkerSizes = serde_json::from_str(&line).map_err(|e| {
                std::io::Error::other(format!("worker {k} ({first}:{count}) did not start: {e}"))
            })?;
            workers.push(Worker {
                child,
                stdin,
                stdout,
                sizes,
            });
            first += count;
        }
        let s = workers[0].sizes;
        Ok(Self {
            sizes: WorkerSizes { worlds, ..s },
            workers: RefCell::new(workers),
        })
    }
}

/// A worker that cannot answer ends the run: the PPO loop has no partial batch to go on with,
/// and the [`Rollout`] seam has no error path (the in-process worlds cannot fail).
fn fail(what: &str, e: std::io::Error) -> ! {
    panic!("rollout worker process: {what}: {e} (see the worker's message above)");
}

impl Rollout for ProcessRollout {
    fn worlds(&self) -> usize {
        self.sizes.worlds
    }

    fn actor_obs_len(&self) -> usize {
        self.sizes.actor_len
    }

    fn critic_obs_len(&self) -> usize {
        self.sizes.critic_len
    }

    fn action_len(&self) -> usize {
        self.sizes.action_len
    }

    fn observe(&self, actor: &mut [f32], critic: &mut [f32]) {
        let mut workers = self.workers.borrow_mut();
        let (a, c) = (self.sizes.actor_len, self.sizes.critic_len);
        for w in workers.iter_mut() {
            if let Err(e) = w.request(b'O', &[]) {
                fail("observe", e);
            }
        }
        let mut first = 0;
        for w in workers.iter_mut() {
            let n = w.sizes.worlds;
            let got = read_f32(&mut w.stdout, &mut actor[first * a..(first + n) * a])
                .and_then(|()| read_f32(&mut w.stdout, &mut critic[first * c..(first + n) * c]));
            if let Err(e) = got {
                fail("observe", e);
            }
            first += n;
        }
    }

    fn step(&mut self, actions: &[f32], out: &mut StepBatch) {
        let m = self.sizes.action_len;
        let workers = self.workers.get_mut();
        let mut first = 0;
        for w in workers.iter_mut() {
            let n = w.sizes.worlds;
            if let Err(e) = w.request(b'S', &actions[first * m..(first + n) * m]) {
                fail("step", e);
            }
            first += n;
        }
        let mut first = 0;
        for w in workers.iter_mut() {
            let n = w.sizes.worlds;
            let mut flags = vec![0u8; 2 * n];
            let got = read_f32(&mut w.stdout, &mut out.rewards[first..first + n])
                .and_then(|()| w.stdout.read_exact(&mut flags));
            if let Err(e) = got {
                fail("step", e);
            }
            for i in 0..n {
                out.dones[first + i] = flags[i] != 0;
                out.timeouts[first + i] = flags[n + i] != 0;
            }
            first += n;
        }
    }

    fn take_episode_stats(&mut self) -> EpisodeStats {
        let workers = self.workers.get_mut();
        let mut parts = Vec::with_capacity(workers.len());
        for w in workers.iter_mut() {
            let mut line = String::new();
            let got = w
                .request(b'E', &[])
                .and_then(|()| w.stdout.read_line(&mut line).map(|_| ()))
                .and_then(|()| serde_json::from_str(&line).map_err(std::io::Error::other));
            match got {
                Ok(stats) => parts.push(stats),
                Err(e) => fail("episode statistics", e),
            }
        }
        EpisodeStats::merge(&parts)
    }
}

impl Drop for ProcessRollout {
    fn drop(&mut self) {
        // Closing a child's stdin ends its loop.
        for w in self.workers.get_mut().drain(..) {
            drop(w.stdin);
            let mut child = w.child;
            let _ = child.wait();
        }
    }
}
