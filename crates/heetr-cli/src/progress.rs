//! The progress bar of `heetr collect` and `heetr import`, drawn from heetr-collect's reports.

use std::sync::OnceLock;

use indicatif::{ProgressBar, ProgressStyle};

/// A bar counting `unit` (episodes, demos), made when the work ahead is known.
pub struct Bar {
    unit: &'static str,
    bar: OnceLock<ProgressBar>,
}

impl Bar {
    pub fn new(unit: &'static str) -> Self {
        Bar {
            unit,
            bar: OnceLock::new(),
        }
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
}
