//! K env servers, one worker thread each, and the one rule for a server that fails.

use std::panic::AssertUnwindSafe;
use std::sync::{Condvar, Mutex};

use crate::client::{EnvClient, ServerConfig};
use crate::error::{EnvError, Result};

/// K independently running servers. Each env lives inside its own server process (created
/// there, never inherited across a fork); [`EnvPool::run`] drives each from its own thread.
#[derive(Debug)]
pub struct EnvPool {
    cfg: ServerConfig,
    clients: Vec<EnvClient>,
}

/// Hands out jobs and takes back what they did; called under one lock, so what `next` returns
/// may depend on everything `done` has seen.
pub trait Dispatch<R, E> {
    type Job: Send;
    /// The next job, or `None` when there is nothing to run now; asked again after every
    /// finished job, and the pool stops once it says `None` with nothing in flight.
    fn next(&mut self) -> Option<Self::Job>;
    /// A job's outcome. An `Err` came from a server that is then dropped.
    fn done(&mut self, job: Self::Job, result: std::result::Result<R, E>);
}

struct Shared<D> {
    dispatch: D,
    in_flight: usize,
}

impl EnvPool {
    /// Start `k` servers in parallel (imports and GL init overlap). Fails with the first error;
    /// servers already started are shut down.
    pub fn spawn(cfg: &ServerConfig, k: usize) -> Result<EnvPool> {
        Self::grow(cfg, Vec::new(), k)
    }

    /// `started` (a server already used to probe the env, say) plus new ones up to `k` in all.
    pub fn grow(cfg: &ServerConfig, started: Vec<EnvClient>, k: usize) -> Result<EnvPool> {
        let missing = k.max(1).saturating_sub(started.len());
        let results: Vec<Result<EnvClient>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..missing)
                .map(|_| s.spawn(|| EnvClient::spawn(cfg)))
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("spawn thread panicked"))
                .collect()
        });
        let mut clients = started;
        for r in results {
            clients.push(r?);
        }
        Ok(EnvPool {
            cfg: cfg.clone(),
            clients,
        })
    }

    pub fn len(&self) -> usize {
        self.clients.len()
    }

    pub fn is_empty(&self) -> bool {
        self.clients.is_empty()
    }

    /// Runs `dispatch`'s jobs on the servers, `work` on each worker's own server and state `S`
    /// (made in the worker's thread, so it need not be `Send`). The failure rule: a job that
    /// fails drops its server and state (a server that failed cannot be trusted), the job is
    /// reported failed, and that worker's next job starts a new server (a start that fails is
    /// that job's error); the other workers go on. Servers are closed at the end.
    pub fn run<D, S, R, E>(
        self,
        dispatch: D,
        work: impl Fn(&mut EnvClient, &mut S, &D::Job) -> std::result::Result<R, E> + Sync,
    ) -> D
    where
        D: Dispatch<R, E> + Send,
        S: Default,
        E: From<EnvError>,
    {
        let shared = Mutex::new(Shared {
            dispatch,
            in_flight: 0,
        });
        let wake = Condvar::new();
        let cfg = &self.cfg;
        std::thread::scope(|s| {
            for (w, client) in self.clients.into_iter().enumerate() {
                let (shared, wake, work) = (&shared, &wake, &work);
                std::thread::Builder::new()
                    .name(format!("env-{w}"))
                    .spawn_scoped(s, move || worker(cfg, client, shared, wake, work))
                    .expect("spawn an env worker thread");
            }
        });
        shared
            .into_inner()
            .unwrap_or_else(|p| p.into_inner())
            .dispatch
    }
}

fn worker<D, S, R, E>(
    cfg: &ServerConfig,
    client: EnvClient,
    shared: &Mutex<Shared<D>>,
    wake: &Condvar,
    work: &(impl Fn(&mut EnvClient, &mut S, &D::Job) -> std::result::Result<R, E> + Sync),
) where
    D: Dispatch<R, E>,
    S: Default,
    E: From<EnvError>,
{
    // However this thread ends (a panic in `dispatch` included), the others re-check the queue.
    struct WakeOnExit<'a>(&'a Condvar);
    impl Drop for WakeOnExit<'_> {
        fn drop(&mut self) {
            self.0.notify_all();
        }
    }
    let _wake_on_exit = WakeOnExit(wake);
    let lock = || shared.lock().unwrap_or_else(|p| p.into_inner());
    let mut env = Some(client);
    let mut state = S::default();
    loop {
        let job = {
            let mut g = lock();
            loop {
                if let Some(job) = g.dispatch.next() {
                    g.in_flight += 1;
                    break Some(job);
                }
                if g.in_flight == 0 {
                    break None;
                }
                g = wake.wait(g).unwrap_or_else(|p| p.into_inner());
            }
        };
        let Some(job) = job else { break };
        let run = std::panic::catch_unwind(AssertUnwindSafe(|| match env.as_mut() {
            Some(e) => work(e, &mut state, &job),
            None => match EnvClient::spawn(cfg) {
                Ok(e) => work(env.insert(e), &mut state, &job),
                Err(e) => Err(E::from(e)),
            },
        }));
        let result = match run {
            Ok(r) => r,
            Err(panic) => {
                // A bug, not a server failure: let the others finish, then the scope re-raises.
                lock().in_flight -= 1;
                wake.notify_all();
                std::panic::resume_unwind(panic);
            }
        };
        if result.is_err() {
            env = None; // dropped: a server that failed is stopped, not asked to close
            state = S::default();
        }
        let mut g = lock();
        g.in_flight -= 1;
        g.dispatch.done(job, result);
        drop(g);
        wake.notify_all();
    }
    if let Some(e) = env {
        let _ = e.close();
    }
}
