//! The sweep spec (TOML, unknown fields rejected) and its expansion into jobs.
//!
//! ```toml
//! out = "runs/figure2-tiny"          # sweep directory, relative to the working directory
//! name = "figure2"                   # stem of the aggregates: figure2.csv, .json, .md (default)
//!
//! [[pretrain]]                       # stage 1: one job per entry (`heetr pretrain`)
//! name = "heetr"
//! config = "configs/metaworld/pretrain-heetr-tiny.toml"
//! set = ["train.steps=10"]
//!
//! [[method]]                         # a curve of the figure
//! name = "no-pretraining"
//! label = "HEETR (no pretr)"
//! config = "configs/figure2/scratch-tiny.toml"   # no `init`: trained with `heetr pretrain`
//!
//! [[method]]
//! name = "heetr"
//! label = "HEETR"
//! init = "heetr"                     # a [[pretrain]] name: `heetr finetune --init <its run>`
//! config = "configs/metaworld/finetune-tiny.toml"
//!
//! [grid]                             # stage 2: tasks x demos x methods x seeds cells
//! tasks = ["door-lock-v3"]
//! demos = [5, 10]
//! seeds = [0]
//! methods = ["no-pretraining", "heetr"]   # optional, default: every [[method]]
//! pretrain_seeds = [0, 1, 2]         # optional: each [[pretrain]] once per seed (`train.seed`),
//!                                    # crossed with `seeds` in the cells that fine-tune from it
//!
//! [cell]                             # overrides added to every cell's training
//! set = ['datasets.0.filter.tasks=["{task}"]', "datasets.0.filter.shortest={demos}", "train.seed={seed}"]
//!
//! [eval]
//! episodes = 50
//! max_steps = 500
//! args = ["--seed", "{seed}"]
//!
//! paired = [["heetr", "no-video"]]  # optional, top level: a minus b on the same starts and seeds
//!
//! [reference]                        # optional: published numbers, a column of the .md table
//! label = "paper"
//! success = { door-lock-v3 = 0.9 }   # per task, a fraction in [0, 1]
//! ```
//! Placeholders in `set` and `args`: `{task}`, `{demos}`, `{seed}`, `{method}`, `{cell}`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Result, SweepError};

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Spec {
    /// Sweep directory: `pretrain/`, `cells/`, `logs/`, `slurm/`, the aggregates.
    pub out: PathBuf,
    /// The `heetr` binary the jobs run. Default: the binary running the sweep.
    #[serde(default)]
    pub heetr: Option<PathBuf>,
    /// File stem of the aggregates (`<name>.csv`, `.json`, `.md`). Default: `figure2`.
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default)]
    pub pretrain: Vec<PretrainSpec>,
    #[serde(default)]
    pub method: Vec<MethodSpec>,
    pub grid: GridSpec,
    #[serde(default)]
    pub cell: CellSpec,
    pub eval: EvalSpec,
    #[serde(default)]
    pub reference: Option<ReferenceSpec>,
    /// Method pairs `[a, b]` compared on the same starts and seeds (a minus b, with intervals;
    /// `paired.rs`). A top-level key: write it before the first table.
    #[serde(default)]
    pub paired: Vec<[String; 2]>,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PretrainSpec {
    pub name: String,
    pub config: PathBuf,
    #[serde(default)]
    pub set: Vec<String>,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MethodSpec {
    pub name: String,
    /// Legend label. Default: the name.
    #[serde(default)]
    pub label: Option<String>,
    /// A `[[pretrain]]` name. Absent: trained from scratch with `heetr pretrain`.
    #[serde(default)]
    pub init: Option<String>,
    pub config: PathBuf,
    #[serde(default)]
    pub set: Vec<String>,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct GridSpec {
    pub tasks: Vec<String>,
    pub demos: Vec<u32>,
    pub seeds: Vec<u64>,
    #[serde(default)]
    pub methods: Option<Vec<String>>,
    /// Pretraining draws: each `[[pretrain]]` runs once per seed (`--set train.seed=S`, ids
    /// `pretrain.NAME.pS`), and every cell that fine-tunes from it runs once per draw
    /// (`METHOD.TASK.dD.pS.sS`), so the seeds sample the pretraining as well as the fine-tuning.
    /// Absent: one pretraining per entry, with its config's seed.
    #[serde(default)]
    pub pretrain_seeds: Option<Vec<u64>>,
}

#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CellSpec {
    #[serde(default)]
    pub set: Vec<String>,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EvalSpec {
    pub episodes: u32,
    pub max_steps: u32,
    #[serde(default)]
    pub args: Vec<String>,
    /// `final` (default: the number a run ends with) or `every`: every checkpoint each run kept
    /// is evaluated too, and the aggregate adds PLEX's best-of-N beside the final one.
    #[serde(default)]
    pub checkpoints: CheckpointsSpec,
    /// Share the expert's rollouts from the eval starts between cells (`heetr eval
    /// --expert-cache OUT/expert-cache`); the results are the same without it, only slower.
    #[serde(default = "yes")]
    pub expert_cache: bool,
}

fn yes() -> bool {
    true
}

/// Which checkpoints of a cell's run its eval scores.
#[derive(Debug, Clone, Copy, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum CheckpointsSpec {
    #[default]
    Final,
    Every,
}

/// Published success rates to print beside ours (a column of the aggregate's markdown table).
#[derive(Debug, Clone, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ReferenceSpec {
    /// Column header, e.g. `paper`.
    pub label: String,
    /// Task -> success rate as a fraction in [0, 1]; tasks outside the grid are ignored.
    pub success: BTreeMap<String, f64>,
}

/// What a job trains and evaluates.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum JobKind {
    Pretrain {
        name: String,
        /// The draw (`grid.pretrain_seeds`), None without them.
        seed: Option<u64>,
    },
    Cell {
        task: String,
        demos: u32,
        seed: u64,
        /// The pretraining draw this cell fine-tunes from (`grid.pretrain_seeds`).
        pretrain_seed: Option<u64>,
        method: String,
        label: String,
        /// Index of the pretraining job this cell fine-tunes from.
        init: Option<usize>,
    },
}

/// One unit of work: one pretraining, or one training + eval cell. The index is stable for a
/// given spec (pretrainings first, then cells in task, demos, method, seed order) and is the
/// Slurm array task id.
#[derive(Debug, Clone, Serialize)]
pub struct Job {
    pub index: usize,
    pub id: String,
    pub kind: JobKind,
    /// `<out>/pretrain/<name>` or `<out>/cells/<id>`; holds `run/`, `eval/`, the markers.
    pub dir: PathBuf,
    pub log: PathBuf,
    /// Argument vectors run one after another (without the program).
    pub steps: Vec<Vec<String>>,
}

impl Job {
    /// The done marker: a cell's copy of its eval `results.json`, or a pretraining's summary.
    pub fn results(&self) -> PathBuf {
        self.dir.join("results.json")
    }
    pub fn failed_marker(&self) -> PathBuf {
        self.dir.join("failed.json")
    }
    pub fn started_marker(&self) -> PathBuf {
        self.dir.join("started.json")
    }
    pub fn run_dir(&self) -> PathBuf {
        self.dir.join("run")
    }
    pub fn eval_dir(&self) -> PathBuf {
        self.dir.join("eval")
    }
    pub fn is_pretrain(&self) -> bool {
        matches!(self.kind, JobKind::Pretrain { .. })
    }
    pub fn init(&self) -> Option<usize> {
        match self.kind {
            JobKind::Cell { init, .. } => init,
            JobKind::Pretrain { .. } => None,
        }
    }
}

fn bad(msg: impl Into<String>) -> SweepError {
    SweepError::Spec(msg.into())
}

impl Spec {
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(SweepError::io(path))?;
        let spec: Spec = toml::from_str(&text).map_err(|e| SweepError::Parse {
            path: path.to_path_buf(),
            msg: e.message().to_string(),
        })?;
        spec.check()?;
        Ok(spec)
    }

    /// File stem of the aggregates.
    pub fn name(&self) -> &str {
        self.name.as_deref().unwrap_or("figure2")
    }

    fn check(&self) -> Result<()> {
        if let Some(n) = &self.name {
            check_name("sweep", n)?;
        }
        if let Some(r) = &self.reference {
            for (task, &v) in &r.success {
                if !(0.0..=1.0).contains(&v) {
                    return Err(bad(format!(
                        "reference.success.{task} = {v}: a success rate is a fraction in [0, 1]"
                    )));
                }
            }
        }
        let mut names = BTreeSet::new();
        for p in &self.pretrain {
            check_name("pretrain", &p.name)?;
            if !names.insert(p.name.as_str()) {
                return Err(bad(format!("pretrain {:?} is listed twice", p.name)));
            }
        }
        let mut methods = BTreeSet::new();
        for m in &self.method {
            check_name("method", &m.name)?;
            if !methods.insert(m.name.as_str()) {
                return Err(bad(format!("method {:?} is listed twice", m.name)));
            }
            if let Some(i) = &m.init {
                if !names.contains(i.as_str()) {
                    return Err(bad(format!(
                        "method {:?}: init {i:?} is not a [[pretrain]] name (have {:?})",
                        m.name, names
                    )));
                }
            }
        }
        if let Some(sel) = &self.grid.methods {
            for m in sel {
                if !methods.contains(m.as_str()) {
                    return Err(bad(format!(
                        "grid.methods: {m:?} is not a [[method]] name (have {methods:?})"
                    )));
                }
            }
        }
        let selected: BTreeSet<&str> = self.methods().iter().map(|m| m.name.as_str()).collect();
        for pair in &self.paired {
            for m in pair {
                if !selected.contains(m.as_str()) {
                    return Err(bad(format!(
                        "paired: {m:?} is not a method of the grid (have {selected:?})"
                    )));
                }
            }
            if pair[0] == pair[1] {
                return Err(bad(format!(
                    "paired: {:?} is compared with itself",
                    pair[0]
                )));
            }
        }
        for t in &self.grid.tasks {
            check_name("task", t)?;
        }
        let empty = |what: &str, n: usize| {
            if n == 0 {
                Err(bad(format!("grid.{what} is empty")))
            } else {
                Ok(())
            }
        };
        empty("tasks", self.grid.tasks.len())?;
        empty("demos", self.grid.demos.len())?;
        empty("seeds", self.grid.seeds.len())?;
        if let Some(ps) = &self.grid.pretrain_seeds {
            empty("pretrain_seeds", ps.len())?;
            if ps.iter().collect::<BTreeSet<_>>().len() != ps.len() {
                return Err(bad(format!(
                    "grid.pretrain_seeds {ps:?} lists a seed twice"
                )));
            }
            if self.pretrain.is_empty() {
                return Err(bad(
                    "grid.pretrain_seeds without a [[pretrain]]: nothing to seed",
                ));
            }
            for p in &self.pretrain {
                if p.set
                    .iter()
                    .any(|s| s.trim_start().starts_with("train.seed"))
                {
                    return Err(bad(format!(
                        "pretrain {:?} sets train.seed, and grid.pretrain_seeds sets it too: drop one",
                        p.name
                    )));
                }
            }
        }
        if self.method.is_empty() {
            return Err(bad("no [[method]]: nothing to train"));
        }
        if self.eval.episodes == 0 {
            return Err(bad("eval.episodes must be at least 1"));
        }
        Ok(())
    }

    /// Each `[[pretrain]]`'s draws: `grid.pretrain_seeds`, or one undrawn pretraining.
    fn pretrain_draws(&self) -> Vec<Option<u64>> {
        match &self.grid.pretrain_seeds {
            None => vec![None],
            Some(v) => v.iter().copied().map(Some).collect(),
        }
    }

    /// The pretraining draws `m`'s cells run once each: those of its `init`, and one undrawn
    /// run for a method trained from scratch (it has no pretraining to draw).
    pub fn draws(&self, m: &MethodSpec) -> Vec<Option<u64>> {
        match m.init {
            Some(_) => self.pretrain_draws(),
            None => vec![None],
        }
    }

    /// The selected methods, in spec order.
    pub fn methods(&self) -> Vec<&MethodSpec> {
        match &self.grid.methods {
            None => self.method.iter().collect(),
            Some(sel) => sel
                .iter()
                .filter_map(|n| self.method.iter().find(|m| &m.name == n))
                .collect(),
        }
    }

    /// Every job of the sweep, pretrainings first.
    pub fn expand(&self) -> Result<Vec<Job>> {
        let out = &self.out;
        let mut jobs = Vec::new();
        let draws = self.pretrain_draws();
        for p in &self.pretrain {
            for &draw in &draws {
                let tag = format!("{}{}", p.name, draw_tag(draw));
                let id = format!("pretrain.{tag}");
                let dir = out.join("pretrain").join(&tag);
                let mut args = vec![
                    "pretrain".to_string(),
                    "--config".into(),
                    path_str(&p.config),
                    "--out".into(),
                    path_str(&dir.join("run")),
                    "--resume".into(),
                ];
                for s in &p.set {
                    args.push("--set".into());
                    args.push(s.clone());
                }
                if let Some(seed) = draw {
                    args.extend(["--set".into(), format!("train.seed={seed}")]);
                }
                jobs.push(Job {
                    index: jobs.len(),
                    log: out.join("logs").join(format!("{id}.log")),
                    id,
                    kind: JobKind::Pretrain {
                        name: p.name.clone(),
                        seed: draw,
                    },
                    dir,
                    steps: vec![args],
                });
            }
        }
        let methods = self.methods();
        for task in &self.grid.tasks {
            for &demos in &self.grid.demos {
                for m in &methods {
                    for draw in self.draws(m) {
                        for &seed in &self.grid.seeds {
                            let job = self.cell(&jobs, task, demos, m, draw, seed)?;
                            jobs.push(job);
                        }
                    }
                }
            }
        }
        Ok(jobs)
    }

    /// One training + eval cell; `jobs` holds the pretrainings already expanded.
    fn cell(
        &self,
        jobs: &[Job],
        task: &str,
        demos: u32,
        m: &MethodSpec,
        draw: Option<u64>,
        seed: u64,
    ) -> Result<Job> {
        let out = &self.out;
        let id = format!("{}.{task}.d{demos}{}.s{seed}", m.name, draw_tag(draw));
        let dir = out.join("cells").join(&id);
        let vars = Vars {
            task,
            demos,
            seed,
            method: &m.name,
            cell: &id,
        };
        let init = m.init.as_ref().map(|n| {
            jobs.iter()
                .position(|j| matches!(&j.kind, JobKind::Pretrain { name, seed: s } if name == n && *s == draw))
                .expect("check() made init a [[pretrain]] name, expand() made its draws")
        });
        let mut train = vec![match init {
            None => "pretrain".to_string(),
            Some(_) => "finetune".to_string(),
        }];
        train.extend(["--config".into(), path_str(&m.config)]);
        if let Some(i) = init {
            train.extend(["--init".into(), path_str(&jobs[i].run_dir())]);
        }
        train.extend([
            "--out".into(),
            path_str(&dir.join("run")),
            "--resume".into(),
        ]);
        for s in m.set.iter().chain(&self.cell.set) {
            train.push("--set".into());
            train.push(vars.fill(s)?);
        }
        let mut eval = vec![
            "eval".to_string(),
            "--checkpoint".into(),
            path_str(&dir.join("run")),
            "--task".into(),
            task.to_string(),
            "--episodes".into(),
            self.eval.episodes.to_string(),
            "--max-steps".into(),
            self.eval.max_steps.to_string(),
            "--out".into(),
            path_str(&dir.join("eval")),
        ];
        if self.eval.checkpoints == CheckpointsSpec::Every {
            eval.push("--every-checkpoint".into());
        }
        if self.eval.expert_cache {
            eval.push("--expert-cache".into());
            eval.push(path_str(&out.join("expert-cache")));
        }
        for a in &self.eval.args {
            eval.push(vars.fill(a)?);
        }
        Ok(Job {
            index: jobs.len(),
            log: out.join("logs").join(format!("{id}.log")),
            kind: JobKind::Cell {
                task: task.to_string(),
                demos,
                seed,
                pretrain_seed: draw,
                method: m.name.clone(),
                label: m.label.clone().unwrap_or_else(|| m.name.clone()),
                init,
            },
            id,
            dir,
            steps: vec![train, eval],
        })
    }
}

/// `.pS` for pretraining draw S in job ids and directories, nothing without draws.
fn draw_tag(draw: Option<u64>) -> String {
    draw.map(|s| format!(".p{s}")).unwrap_or_default()
}

fn check_name(what: &str, name: &str) -> Result<()> {
    let ok = !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(bad(format!(
            "{what} name {name:?}: use letters, digits, '-' and '_' only"
        )))
    }
}

fn path_str(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

struct Vars<'a> {
    task: &'a str,
    demos: u32,
    seed: u64,
    method: &'a str,
    cell: &'a str,
}

impl Vars<'_> {
    fn fill(&self, template: &str) -> Result<String> {
        let mut out = String::new();
        let mut rest = template;
        while let Some(start) = rest.find('{') {
            out.push_str(&rest[..start]);
            let after = &rest[start + 1..];
            let Some(end) = after.find('}') else {
                out.push_str(&rest[start..]);
                return Ok(out);
            };
            let key = &after[..end];
            let val = match key {
                "task" => self.task.to_string(),
                "demos" => self.demos.to_string(),
                "seed" => self.seed.to_string(),
                "method" => self.method.to_string(),
                "cell" => self.cell.to_string(),
                // Not a placeholder (e.g. a TOML inline table): keep it verbatim.
                k if k.contains(['=', ' ', '"', ',']) || k.is_empty() => format!("{{{k}}}"),
                k => {
                    return Err(bad(format!(
                        "{template:?}: unknown placeholder {{{k}}} (have {{task}}, {{demos}}, {{seed}}, {{method}}, {{cell}})"
                    )))
                }
            };
            out.push_str(&val);
            rest = &after[end + 1..];
        }
        out.push_str(rest);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) const SPEC: &str = r#"
out = "sweep"
[[pretrain]]
name = "heetr"
config = "pre.toml"
set = ["train.steps=3"]
[[method]]
name = "scratch"
config = "scratch.toml"
[[method]]
name = "heetr"
label = "HEETR"
init = "heetr"
config = "ft.toml"
[grid]
tasks = ["door-lock-v3", "box-close-v3"]
demos = [5, 10]
seeds = [0, 1]
[cell]
set = ['datasets.0.filter.tasks=["{task}"]', "datasets.0.filter.shortest={demos}", "train.seed={seed}"]
[eval]
episodes = 3
max_steps = 20
args = ["--seed", "{seed}"]
"#;

    fn parse(s: &str) -> Result<Spec> {
        let spec: Spec = toml::from_str(s).map_err(|e| bad(e.to_string()))?;
        spec.check()?;
        Ok(spec)
    }

    #[test]
    fn expands_the_grid_pretrain_first() {
        let jobs = parse(SPEC).unwrap().expand().unwrap();
        assert_eq!(jobs.len(), 1 + 2 * 2 * 2 * 2);
        assert_eq!(jobs[0].id, "pretrain.heetr");
        assert_eq!(jobs[1].id, "scratch.door-lock-v3.d5.s0");
        assert_eq!(jobs[1].steps[0][0], "pretrain");
        let ft = jobs
            .iter()
            .find(|j| j.id == "heetr.box-close-v3.d10.s1")
            .unwrap();
        assert_eq!(ft.init(), Some(0));
        let a = ft.steps[0].join(" ");
        assert!(a.starts_with("finetune --config ft.toml --init sweep/pretrain/heetr/run"));
        assert!(
            a.contains(r#"datasets.0.filter.tasks=["box-close-v3"]"#),
            "{a}"
        );
        assert!(a.contains("datasets.0.filter.shortest=10 --set train.seed=1"));
        let e = ft.steps[1].join(" ");
        assert!(
            e.ends_with(
                "--out sweep/cells/heetr.box-close-v3.d10.s1/eval --expert-cache sweep/expert-cache --seed 1"
            ),
            "{e}"
        );
        assert!(
            !e.contains("--every-checkpoint"),
            "final is the default: {e}"
        );
        for (i, j) in jobs.iter().enumerate() {
            assert_eq!(j.index, i);
        }
    }

    #[test]
    fn rejects_unknown_fields_and_bad_references() {
        let e = parse(&SPEC.replace("episodes = 3", "episodes = 3\nepisodez = 4")).unwrap_err();
        assert!(e.to_string().contains("episodez"), "{e}");
        let e = parse(&SPEC.replace("init = \"heetr\"", "init = \"nope\"")).unwrap_err();
        assert!(e.to_string().contains("not a [[pretrain]] name"), "{e}");
        let e = parse(&SPEC.replace("{seed}\"]\n[eval]", "{sed}\"]\n[eval]"))
            .unwrap()
            .expand()
            .unwrap_err();
        assert!(e.to_string().contains("unknown placeholder {sed}"), "{e}");
    }

    #[test]
    fn name_and_reference() {
        let spec = parse(SPEC).unwrap();
        assert_eq!(spec.name(), "figure2");
        assert_eq!(spec.reference, None);
        let s = format!(
            "name = \"robosuite_table\"\n{SPEC}[reference]\nlabel = \"paper\"\nsuccess = {{ door-lock-v3 = 0.976, Lift = 0.5 }}\n"
        );
        let spec = parse(&s).unwrap();
        assert_eq!(spec.name(), "robosuite_table");
        let r = spec.reference.as_ref().unwrap();
        assert_eq!(r.label, "paper");
        assert_eq!(r.success["door-lock-v3"], 0.976);
        let e = parse(&s.replace("0.976", "97.6")).unwrap_err();
        assert!(e.to_string().contains("fraction in [0, 1]"), "{e}");
        let e = parse(&s.replace("robosuite_table", "rs/table")).unwrap_err();
        assert!(e.to_string().contains("sweep name"), "{e}");
        let e = parse(&s.replace("label = \"paper\"", "lable = \"paper\"")).unwrap_err();
        assert!(e.to_string().contains("lable"), "{e}");
    }

    #[test]
    fn pretraining_draws_cross_the_fine_tuning_seeds() {
        let s = SPEC.replace("seeds = [0, 1]", "seeds = [0, 1]\npretrain_seeds = [3, 4]");
        let jobs = parse(&s).unwrap().expand().unwrap();
        // 2 draws; scratch: 2 tasks x 2 demos x 2 seeds; heetr: the same x 2 draws
        assert_eq!(jobs.len(), 2 + 8 + 16);
        assert_eq!(jobs[0].id, "pretrain.heetr.p3");
        assert!(jobs[0].steps[0]
            .join(" ")
            .ends_with("--set train.steps=3 --set train.seed=3"));
        assert!(jobs[1].dir.ends_with("pretrain/heetr.p4"));
        let ft = jobs
            .iter()
            .find(|j| j.id == "heetr.box-close-v3.d10.p4.s1")
            .unwrap();
        assert_eq!(ft.init(), Some(1));
        assert!(ft.steps[0]
            .join(" ")
            .contains("--init sweep/pretrain/heetr.p4/run"));
        assert!(
            ft.steps[0].join(" ").contains("--set train.seed=1"),
            "the fine-tuning seed"
        );
        assert!(
            jobs.iter().any(|j| j.id == "scratch.door-lock-v3.d5.s0"),
            "scratch has no draw"
        );
        assert!(!jobs
            .iter()
            .any(|j| j.id.starts_with("scratch.") && j.id.contains(".p")));
        for (bad_grid, msg) in [
            ("pretrain_seeds = []", "grid.pretrain_seeds is empty"),
            ("pretrain_seeds = [1, 1]", "lists a seed twice"),
        ] {
            let e = parse(&SPEC.replace("seeds = [0, 1]", &format!("seeds = [0, 1]\n{bad_grid}")))
                .unwrap_err();
            assert!(e.to_string().contains(msg), "{e}");
        }
        let e =
            parse(&s.replace("set = [\"train.steps=3\"]", "set = [\"train.seed=9\"]")).unwrap_err();
        assert!(e.to_string().contains("sets train.seed"), "{e}");
    }

    #[test]
    fn method_selection() {
        let s = SPEC.replace("seeds = [0, 1]", "seeds = [0]\nmethods = [\"heetr\"]");
        let jobs = parse(&s).unwrap().expand().unwrap();
        assert_eq!(jobs.len(), 1 + 4);
        assert!(jobs[1..].iter().all(|j| j.id.starts_with("heetr.")));
    }
}
