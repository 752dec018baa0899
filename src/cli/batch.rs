//! `derma batch MANIFEST.toml`: runs a manifest's jobs one after another, each a child
//! `derma render` using all cores, with a progress bar over jobs and a summary CSV rewritten after
//! every job. A rerun skips finished jobs and resumes an interrupted one from its checkpoint; a
//! failing job is recorded and the batch goes on; the exit status says whether any failed.
use crate::batch::{finished, outputs, write_summary, Manifest, Row};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// Arguments of `derma batch`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The manifest (TOML: `out_dir`, `[defaults]`, `[[job]]`, `[[sweep]]`; see docs/BATCH.md).
    pub manifest: PathBuf,
    /// List the jobs (name, scene, overrides) and exit.
    #[arg(long)]
    pub dry_run: bool,
    /// Write a PPM job's checkpoint every K passes, so a killed batch resumes it.
    #[arg(long, default_value_t = 4)]
    pub checkpoint_every: u32,
    /// Run only job K (1-based, as `--dry-run` numbers them) and leave the summary alone — one
    /// scheduler array task per job (scripts/slurm/submit-batch).
    #[arg(long, value_name = "K")]
    pub job: Option<usize>,
    /// Run nothing: write the summary of what the jobs' outputs say (after array tasks).
    #[arg(long, conflicts_with = "job")]
    pub summary_only: bool,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let m = Manifest::load(&a.manifest)?;
    if a.dry_run {
        for (i, j) in m.jobs.iter().enumerate() {
            println!(
                "{:>4}  {}  {}  {}",
                i + 1,
                j.name,
                j.scene.display(),
                j.sets.join(" ")
            );
        }
        println!("{} jobs; outputs in {}", m.jobs.len(), m.out_dir.display());
        return Ok(());
    }
    if let Some(k) = a.job {
        if k == 0 || k > m.jobs.len() {
            anyhow::bail!(
                "--job {k}: the manifest has jobs 1..{} (see --dry-run)",
                m.jobs.len()
            );
        }
    }
    std::fs::create_dir_all(&m.out_dir)
        .map_err(|e| anyhow::anyhow!("{}: {e}", m.out_dir.display()))?;
    let summary = m.out_dir.join("summary.csv");
    let stop = Arc::new(AtomicBool::new(false));
    let child_pid = Arc::new(AtomicU32::new(0));
    {
        let (stop, pid) = (stop.clone(), child_pid.clone());
        let _ = ctrlc::set_handler(move || {
            stop.store(true, Ordering::SeqCst);
            // Pass a SIGTERM sent to the batch alone on to the running job (Ctrl-C reaches it
            // directly through the terminal's process group).
            let p = pid.load(Ordering::SeqCst);
            if p != 0 {
                let _ = Command::new("kill")
                    .args(["-TERM", &p.to_string()])
                    .status();
            }
        });
    }
    let exe = std::env::current_exe()?;
    let bar = indicatif::ProgressBar::new(m.jobs.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} job {pos}/{len} {msg} ETA {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut rows: Vec<Row> = Vec::new();
    let mut failed = 0;
    let mut interrupted = false;
    let write_summary = |rows: &[Row]| -> anyhow::Result<()> {
        if a.job.is_none() {
            write_summary(&summary, rows)?;
        }
        Ok(())
    };
    for (idx, job) in m.jobs.iter().enumerate() {
        if a.job.is_some_and(|k| k != idx + 1) {
            continue;
        }
        let o = outputs(&m.out_dir, job);
        let mut row = Row {
            job: job.name.clone(),
            status: String::new(),
            seconds: 0.0,
            stats: None,
            error: String::new(),
            sets: job.sets.join(" "),
            o: (
                o.png.display().to_string(),
                o.exr.display().to_string(),
                o.stats.display().to_string(),
            ),
        };
        bar.set_message(job.name.clone());
        if interrupted {
            row.status = "pending".into();
            rows.push(row);
            continue;
        }
        if let Some(v) = finished(&o) {
            row.status = "done".into();
            row.seconds = v["seconds"]["total"].as_f64().unwrap_or(0.0);
            row.stats = Some(v);
            rows.push(row);
            bar.inc(1);
            write_summary(&rows)?;
            continue;
        }
        let last_error = || {
            std::fs::read_to_string(&o.log)
                .unwrap_or_default()
                .lines()
                .rev()
                .find(|l| l.starts_with("error:"))
                .unwrap_or("no error line (see the log)")
                .to_string()
        };
        if a.summary_only {
            row.status = "not finished".into();
            if o.log.exists() {
                row.error = last_error();
            }
            failed += 1;
            rows.push(row);
            bar.inc(1);
            write_summary(&rows)?;
            continue;
        }
        let mut cmd = Command::new(&exe);
        cmd.arg("render").arg(&job.scene);
        for s in &job.sets {
            cmd.arg("--set").arg(s);
        }
        cmd.arg("--out")
            .arg(&o.png)
            .arg("--exr")
            .arg(&o.exr)
            .arg("--stats")
            .arg(&o.stats)
            .arg("--checkpoint")
            .arg(&o.ckpt)
            .arg("--checkpoint-every")
            .arg(a.checkpoint_every.to_string());
        let resumed = o.ckpt.exists();
        if resumed {
            cmd.arg("--resume").arg(&o.ckpt);
        }
        // A stale stats file of an interrupted run must not make the job look finished.
        let _ = std::fs::remove_file(&o.stats);
        let log = std::fs::File::create(&o.log)
            .map_err(|e| anyhow::anyhow!("{}: {e}", o.log.display()))?;
        let t = Instant::now();
        let status = cmd
            .stdout(Stdio::null())
            .stderr(Stdio::from(log))
            .spawn()
            .and_then(|mut c| {
                child_pid.store(c.id(), Ordering::SeqCst);
                let s = c.wait();
                child_pid.store(0, Ordering::SeqCst);
                s
            });
        row.seconds = t.elapsed().as_secs_f64();
        match status.map(|s| s.code()) {
            Ok(Some(0)) => {
                row.status = if resumed { "ok (resumed)" } else { "ok" }.into();
                row.stats = finished(&o);
            }
            Ok(Some(130)) => {
                row.status = "interrupted".into();
                interrupted = true;
            }
            Ok(code) => {
                row.status = "failed".into();
                row.error = format!("exit {code:?}: {}", last_error());
                failed += 1;
            }
            Err(e) => {
                row.status = "failed".into();
                row.error = format!("cannot start: {e}");
                failed += 1;
            }
        }
        if stop.load(Ordering::SeqCst) {
            interrupted = true;
        }
        rows.push(row);
        bar.inc(1);
        write_summary(&rows)?;
    }
    bar.finish_and_clear();
    let ok = rows
        .iter()
        .filter(|r| r.status.starts_with("ok") || r.status == "done")
        .count();
    eprintln!(
        "derma: batch {}: {ok} of {} jobs finished, {failed} failed or not finished{}",
        a.manifest.display(),
        rows.len(),
        if a.job.is_some() {
            String::new()
        } else {
            format!("; summary {}", summary.display())
        }
    );
    if interrupted {
        return Err(crate::cli::Exit {
            code: crate::cli::EXIT_INTERRUPTED,
            message: "batch interrupted: rerun the same manifest to continue".into(),
        }
        .into());
    }
    if failed > 0 {
        anyhow::bail!(
            "{failed} of {} jobs failed or did not finish (see {})",
            rows.len(),
            if a.job.is_some() {
                m.out_dir.display().to_string()
            } else {
                summary.display().to_string()
            }
        );
    }
    Ok(())
}
