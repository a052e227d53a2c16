//! `heetr sweep`: grid -> jobs, idempotent reruns, failure reporting, `--only`, status,
//! aggregation, Slurm scripts (dry run). The jobs run a stand-in `heetr` (a shell script that
//! logs its calls and writes an eval results.json), so these tests need no simulator; the real
//! end-to-end runs (local launcher and single-node Slurm) are `scripts/test_sweep.sh`, called
//! by the end-to-end tier's `tests/sweep_e2e.rs`.

mod common;

use std::path::PathBuf;
use std::process::Command;

use common::{text, BIN};

const FAKE: &str = r#"#!/bin/bash
# stand-in heetr: records its calls, fails for cells whose args mention $FAIL_MATCH
echo "$*" >> "$CALLS"
out=""; prev=""
for a in "$@"; do [ "$prev" = "--out" ] && out=$a; prev=$a; done
if [ -n "${FAIL_MATCH:-}" ] && [[ "$*" == *"$FAIL_MATCH"* ]]; then echo "boom: simulated failure" >&2; exit 7; fi
mkdir -p "$out"
if [ "$1" = eval ]; then
  seed=0; prev=""; for a in "$@"; do [ "$prev" = "--seed" ] && seed=$a; prev=$a; done
  printf '{"groups":[{"success_rate":0.%s,"checkpoint_label":"final"}]}' "$((2 + 4 * seed))" > "$out/results.json"
fi
echo "fake $1 done"
"#;

struct Sweep {
    dir: tempfile::TempDir,
}

impl Sweep {
    fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        let fake = dir.path().join("fake-heetr");
        std::fs::write(&fake, FAKE).unwrap();
        Command::new("chmod").arg("+x").arg(&fake).status().unwrap();
        let spec = format!(
            r#"
out = "{out}"
heetr = "{fake}"
[[pretrain]]
name = "heetr"
config = "pre.toml"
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
demos = [5]
seeds = [0, 1]
[cell]
set = ['datasets.0.filter.tasks=["{{task}}"]', "train.seed={{seed}}"]
[eval]
episodes = 2
max_steps = 10
args = ["--seed", "{{seed}}"]
"#,
            out = dir.path().join("out").display(),
            fake = fake.display()
        );
        std::fs::write(dir.path().join("spec.toml"), spec).unwrap();
        Sweep { dir }
    }
    fn spec(&self) -> PathBuf {
        self.dir.path().join("spec.toml")
    }
    fn calls(&self) -> Vec<String> {
        std::fs::read_to_string(self.dir.path().join("calls"))
            .unwrap_or_default()
            .lines()
            .map(String::from)
            .collect()
    }
    fn heetr(&self, args: &[&str], fail: Option<&str>) -> (bool, String) {
        let o = Command::new(BIN)
            .args(args)
            .env("CALLS", self.dir.path().join("calls"))
            .env("FAIL_MATCH", fail.unwrap_or(""))
            .current_dir(self.dir.path())
            .output()
            .unwrap();
        (o.status.success(), text(&o))
    }
}

fn spec_arg(s: &Sweep) -> String {
    s.spec().to_string_lossy().into_owned()
}

#[test]
fn local_run_is_idempotent_and_reports_failures_with_their_log() {
    let s = Sweep::new();
    let spec = spec_arg(&s);
    // box-close cells fail: reported with the log path, the exit is non-zero.
    let (ok, out) = s.heetr(&["sweep", "run", &spec, "-j", "2"], Some("box-close-v3"));
    assert!(!ok, "{out}");
    assert!(
        out.contains("5 ran, 0 skipped (already done), 4 failed"),
        "{out}"
    );
    let log = s.dir.path().join("out/logs/scratch.box-close-v3.d5.s0.log");
    assert!(
        out.contains(&format!(
            "failed: scratch.box-close-v3.d5.s0: `heetr pretrain` failed (exit code 7) (log {})",
            log.display()
        )),
        "{out}"
    );
    assert!(std::fs::read_to_string(&log)
        .unwrap()
        .contains("boom: simulated failure"));
    assert_eq!(
        s.calls().len(),
        1 + 4 * 2 + 4,
        "pretrain, 4 ok cells x 2 steps, 4 failed trainings"
    );

    let (ok, st) = s.heetr(&["sweep", "status", &spec], None);
    assert!(ok, "{st}");
    assert!(
        st.contains("9 jobs: 5 done, 4 failed, 0 started, 0 pending"),
        "{st}"
    );
    assert!(st.contains("FAILED    heetr.box-close-v3.d5.s1"), "{st}");

    // The pretraining and the fine-tune cell got the right command lines (with -j 2 a scratch
    // cell may start beside the pretraining and log first).
    let calls = s.calls();
    assert!(
        calls
            .iter()
            .any(|c| c.starts_with("pretrain --config pre.toml --out ")),
        "{calls:?}"
    );
    assert!(calls
        .iter()
        .any(|c| c.starts_with("finetune --config ft.toml --init ")
            && c.contains(r#"datasets.0.filter.tasks=["door-lock-v3"] --set train.seed=1"#)));

    // Rerun one failed cell alone.
    let before = s.calls().len();
    let (ok, out) = s.heetr(
        &["sweep", "run", &spec, "--only", "heetr.box-close-v3.d5.s1"],
        None,
    );
    assert!(ok, "{out}");
    assert!(out.contains("1 ran, 0 skipped"), "{out}");
    assert_eq!(s.calls().len(), before + 2);

    // Rerun everything: done cells are not recomputed, only the 3 failed ones run.
    let before = s.calls().len();
    let (ok, out) = s.heetr(&["sweep", "run", &spec], None);
    assert!(ok, "{out}");
    assert!(
        out.contains("3 ran, 6 skipped (already done), 0 failed"),
        "{out}"
    );
    assert_eq!(s.calls().len(), before + 6);
    let before = s.calls().len();
    let (ok, out) = s.heetr(&["sweep", "run", &spec], None);
    assert!(ok && out.contains("0 ran, 9 skipped"), "{out}");
    assert_eq!(s.calls().len(), before, "an idempotent rerun runs nothing");

    // Aggregation: rates 0.2 (seed 0) and 0.6 (seed 1) -> mean 0.4, std 0.2828.
    let (ok, out) = s.heetr(&["sweep", "aggregate", &spec], None);
    assert!(ok, "{out}");
    let csv = std::fs::read_to_string(s.dir.path().join("out/figure2.csv")).unwrap();
    let header = "task,demos,method,label,mean,std,n,seeds,missing_seeds,\
                  action_mse_mean,action_mse_std,zero_action_mse,\
                  best_of_n_mean,best_of_n_std,best_of_n_checkpoints,pretrain_seeds\n";
    assert!(csv.starts_with(header), "{csv}");
    // The stand-in evals report no action MSE: those columns stay empty.
    assert!(
        csv.contains("box-close-v3,5,heetr,\"HEETR\",0.4000,0.2828,2,0 1,,,,,,,,\n"),
        "{csv}"
    );
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(s.dir.path().join("out/figure2.json")).unwrap())
            .unwrap();
    assert_eq!(json["points"].as_array().unwrap().len(), 4);
}

#[test]
fn run_cell_by_index_and_a_missing_pretraining() {
    let s = Sweep::new();
    let spec = spec_arg(&s);
    // Job 3 fine-tunes from the pretraining (job 0), which has not run.
    let (ok, out) = s.heetr(&["sweep", "run-cell", &spec, "3"], None);
    assert!(!ok);
    assert!(
        out.contains("its pretraining pretrain.heetr is not done"),
        "{out}"
    );
    let (ok, out) = s.heetr(&["sweep", "run-cell", &spec, "0"], None);
    assert!(ok && out.contains("pretrain.heetr: done"), "{out}");
    let (ok, out) = s.heetr(&["sweep", "run-cell", &spec, "3"], None);
    assert!(ok, "{out}");
    let (ok, out) = s.heetr(&["sweep", "run-cell", &spec, "3"], None);
    assert!(ok && out.contains("already done"), "{out}");
    let (ok, out) = s.heetr(&["sweep", "run-cell", &spec, "99"], None);
    assert!(!ok && out.contains("no job \"99\""), "{out}");
}

#[test]
fn bad_specs_fail_with_one_line() {
    let s = Sweep::new();
    let text = std::fs::read_to_string(s.spec()).unwrap();
    std::fs::write(
        s.spec(),
        text.replace("episodes = 2", "episodes = 2\nepisdes = 3"),
    )
    .unwrap();
    let (ok, out) = s.heetr(&["sweep", "status", &spec_arg(&s)], None);
    assert!(!ok);
    assert!(
        out.starts_with("error: ") && out.contains("episdes"),
        "{out}"
    );
}

#[test]
fn slurm_dry_run_writes_one_array_per_stage_with_dependencies() {
    let s = Sweep::new();
    let spec = spec_arg(&s);
    let (ok, out) = s.heetr(
        &[
            "sweep",
            "run",
            &spec,
            "--launcher",
            "slurm",
            "-j",
            "3",
            "--gpus",
            "1",
            "--cpus",
            "4",
            "--mem",
            "16G",
            "--time",
            "01:00:00",
            "--partition",
            "gpu",
            "--requeue",
            "--dry-run",
        ],
        None,
    );
    assert!(ok, "{out}");
    assert!(out.contains("wrote pretrain: array 0"), "{out}");
    assert!(out.contains("wrote cells-scratch: array 1-2,5-6"), "{out}");
    assert!(
        out.contains("wrote cells-heetr: array 3-4,7-8, afterok:DRYRUN_0"),
        "{out}"
    );
    let dir = s.dir.path().join("out/slurm");
    let script = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().ends_with("cells-heetr.sbatch"))
        .unwrap();
    let text = std::fs::read_to_string(script).unwrap();
    for want in [
        "#SBATCH --array=3-4,7-8%3",
        "#SBATCH --gres=gpu:1",
        "#SBATCH --requeue",
        "#SBATCH --dependency=afterok:DRYRUN_0",
        "sweep run-cell",
        "\"$SLURM_ARRAY_TASK_ID\"",
    ] {
        assert!(text.contains(want), "{want} not in\n{text}");
    }
}

#[test]
fn slurm_submit_records_task_ids_and_never_submits_a_queued_job_twice() {
    let s = Sweep::new();
    let spec = spec_arg(&s);
    let d = s.dir.path();
    let write_exe = |name: &str, body: &str| {
        let p = d.join(name);
        std::fs::write(&p, format!("#!/bin/bash\n{body}\n")).unwrap();
        Command::new("chmod").arg("+x").arg(&p).status().unwrap();
        p
    };
    let sbatch = write_exe(
        "sbatch",
        "echo \"$@\" >> \"$(dirname \"$0\")/sbatch-calls\"; echo 42",
    );
    let queue = d.join("queue");
    let squeue = write_exe("squeue", &format!("cat {}", queue.display()));
    let run = |only: Option<&str>| {
        let mut c = Command::new(BIN);
        c.args(["sweep", "run", &spec, "--launcher", "slurm"]);
        if let Some(o) = only {
            c.args(["--only", o]);
        }
        let o = c
            .env("HEETR_SBATCH", &sbatch)
            .env("HEETR_SQUEUE", &squeue)
            .current_dir(d)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    std::fs::write(&queue, "").unwrap();
    let out = run(None);
    assert!(out.contains("submitted pretrain: array 0 (job 42"), "{out}");
    assert!(
        out.contains("submitted cells-heetr: array 3-4,7-8, afterok:42_0"),
        "{out}"
    );
    let calls = || {
        std::fs::read_to_string(d.join("sbatch-calls"))
            .unwrap()
            .lines()
            .count()
    };
    assert_eq!(calls(), 3);
    // Everything still queued: nothing is submitted again.
    std::fs::write(
        &queue,
        (0..9).map(|i| format!("42_{i}\n")).collect::<String>(),
    )
    .unwrap();
    let out = run(None);
    assert!(
        out.contains(
            "left alone: heetr.box-close-v3.d5.s1 is still queued or running as slurm task 42_8"
        ),
        "{out}"
    );
    assert_eq!(calls(), 3);
    let (_, st) = s.heetr(&["sweep", "status", &spec], None);
    assert!(
        st.contains("pending   scratch.door-lock-v3.d5.s0  submitted as slurm task 42_1"),
        "{st}"
    );
    // Task 1 left the queue without results (cancelled): only it is resubmitted.
    std::fs::write(&queue, "42_0\n").unwrap();
    let out = run(Some("scratch.door-lock-v3.d5.s0"));
    assert!(
        out.contains("submitted cells-scratch: array 1 (job 42"),
        "{out}"
    );
    assert_eq!(calls(), 4);
}

#[test]
fn pretraining_draws_run_once_each_and_their_cells_aggregate_as_runs() {
    let s = Sweep::new();
    let text = std::fs::read_to_string(s.spec())
        .unwrap()
        .replace("seeds = [0, 1]", "seeds = [0, 1]\npretrain_seeds = [0, 1]")
        .replace(
            "tasks = [\"door-lock-v3\", \"box-close-v3\"]",
            "tasks = [\"door-lock-v3\"]",
        );
    std::fs::write(s.spec(), text).unwrap();
    let spec = spec_arg(&s);
    let (ok, out) = s.heetr(&["sweep", "run", &spec, "-j", "2"], None);
    // 2 pretrainings, 2 scratch cells (no draw), 2 draws x 2 seeds of HEETR
    assert!(ok && out.contains("8 ran, 0 skipped"), "{out}");
    let calls = s.calls();
    let pre: Vec<&String> = calls
        .iter()
        .filter(|c| c.starts_with("pretrain --config pre.toml"))
        .collect();
    assert_eq!(pre.len(), 2, "{calls:?}");
    assert!(pre
        .iter()
        .any(|c| c.ends_with("--set train.seed=1") && c.contains("pretrain/heetr.p1/run")));
    let ft = calls
        .iter()
        .find(|c| c.starts_with("finetune") && c.contains("cells/heetr.door-lock-v3.d5.p1.s0/run"))
        .expect("the draw-1 seed-0 cell");
    assert!(
        ft.contains("--init ") && ft.contains("pretrain/heetr.p1/run"),
        "{ft}"
    );
    let (ok, out) = s.heetr(&["sweep", "aggregate", &spec], None);
    assert!(ok, "{out}");
    let csv = std::fs::read_to_string(s.dir.path().join("out/figure2.csv")).unwrap();
    // rates 0.2 / 0.6 for seeds 0 / 1 in both draws: mean 0.4, std of [.2 .6 .2 .6] 0.2309
    assert!(
        csv.contains("door-lock-v3,5,heetr,\"HEETR\",0.4000,0.2309,4,0 1 0 1,,,,,,,,0 0 1 1\n"),
        "{csv}"
    );
    assert!(
        csv.contains("door-lock-v3,5,scratch,\"scratch\",0.4000,0.2828,2,0 1,,,,,,,,\n"),
        "{csv}"
    );
    let md = std::fs::read_to_string(s.dir.path().join("out/figure2.md")).unwrap();
    assert!(md.contains("40.0 +- 23.1 (4 runs, 2 pretrainings)"), "{md}");
    assert!(md.contains("over runs, draw x seed"), "{md}");
}
