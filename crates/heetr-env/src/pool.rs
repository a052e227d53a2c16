//! K env servers for `--workers K`.

use crate::client::{EnvClient, ServerConfig};
use crate::error::Result;

/// K independently running servers. Each env lives inside its own server process (created
/// there, never inherited across a fork); drive each client from its own thread.
#[derive(Debug)]
pub struct EnvPool {
    clients: Vec<EnvClient>,
}

impl EnvPool {
    /// Start `k` servers in parallel (imports and GL init overlap). Fails with the first error;
    /// servers already started are shut down.
    pub fn spawn(cfg: &ServerConfig, k: usize) -> Result<EnvPool> {
        let results: Vec<Result<EnvClient>> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..k.max(1))
                .map(|_| s.spawn(|| EnvClient::spawn(cfg)))
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("spawn thread panicked"))
                .collect()
        });
        let mut clients = Vec::with_capacity(results.len());
        for r in results {
            clients.push(r?);
        }
        Ok(EnvPool { clients })
    }

    pub fn len(&self) -> usize {
        self.clients.len()
    }

    pub fn is_empty(&self) -> bool {
        self.clients.is_empty()
    }

    pub fn clients_mut(&mut self) -> &mut [EnvClient] {
        &mut self.clients
    }

    pub fn into_clients(self) -> Vec<EnvClient> {
        self.clients
    }
}
