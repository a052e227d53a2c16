//! The progress bar of `heetr collect` and `heetr import`, drawn from heetr-collect's reports.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};

use indicatif::{ProgressBar, ProgressStyle};

/// A bar counting `unit` (episodes, demos), made when the work ahead is known.
pub struct Bar {
    unit: &'static str,
    bar: OnceLock<ProgressBar>,
    /// The signal that asked the work to stop (0: none), with [`Bar::stop_on_signals`].
    signal: Option<Arc<AtomicUsize>>,
}

impl Bar {
    pub fn new(unit: &'static str) -> Self {
        Bar {
            unit,
            bar: OnceLock::new(),
            signal: None,
        }
    }

    /// SIGINT (Ctrl-C) and SIGTERM ask the work to stop, as in training: the episodes in flight
    /// are dropped and the run ends with `CollectError::Stopped`; a second signal exits at once.
    /// Only for work that checks `Progress::should_stop`.
    pub fn stop_on_signals(mut self) -> Self {
        self.signal = Some(crate::train::stop_on_signals());
        self
    }

    /// An error of heetr-collect as the binary reports it: a stopped run says which signal
    /// stopped it ("stopped by SIGINT: 12 of 30 episodes written ...") and exits 128 + its
    /// number (130, 143), as a stopped training run does.
    ///
    /// A signal that came before the work started (while the env servers start, say) ends it
    /// with whatever error the stop caused, reported as that stop.
    pub fn report(&self, err: heetr_collect::CollectError) -> anyhow::Error {
        let sig = self
            .signal
            .as_ref()
            .map_or(0, |s| s.load(Ordering::Relaxed) as i32);
        if sig == 0 {
            return err.into();
        }
        let name = match sig {
            signal_hook::consts::SIGINT => "SIGINT".to_string(),
            signal_hook::consts::SIGTERM => "SIGTERM".to_string(),
            n => format!("signal {n}"),
        };
        let msg = match err {
            e @ (heetr_collect::CollectError::Stopped { .. }
            | heetr_collect::CollectError::ExportStopped { .. }) => format!("stopped by {name}: {e}"),
            e => format!(
                "stopped by {name} ({:#}); the episodes on disk are whole, rerun the same command to resume",
                anyhow::Error::from(e)
            ),
        };
        crate::train::Stopped(msg, 128 + sig).into()
    }

    fn with(&self, f: impl FnOnce(&ProgressBar)) {
        if let Some(b) = self.bar.get() {
            f(b)
        }
    }
}

impl heetr_collect::Progress for Bar {
    fn start(&self, total: u64) {
        let bar = ProgressBar::new(total);
        bar.set_style(
            ProgressStyle::with_template(&format!(
                "{{spinner}} [{{elapsed_precise}}] {{wide_bar}} {{pos}}/{{len}} {}  {{per_sec}}  ETA {{eta}}  {{msg}}",
                self.unit
            ))
            .expect("valid template"),
        );
        let _ = self.bar.set(bar);
    }

    fn advance(&self, n: u64) {
        self.with(|b| b.inc(n));
    }

    fn status(&self, text: &str) {
        self.with(|b| b.set_message(text.to_string()));
    }

    fn finish(&self) {
        self.with(|b| b.finish_and_clear());
    }

    fn warning(&self, text: &str) {
        eprintln!("warning: {text}");
    }

    fn should_stop(&self) -> bool {
        self.signal
            .as_ref()
            .is_some_and(|s| s.load(Ordering::Relaxed) != 0)
    }
}
