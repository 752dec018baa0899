//! The one builder of child `derma render` command lines: the experiments' renders
//! ([`crate::lab::Renderer`]), each a process of its own so its wall time and peak memory are
//! its own.
use crate::error::{Error, Result};
use crate::lab::{RenderJob, Rendered, Renderer};
use std::process::{Command, Stdio};
use std::time::Instant;

/// Renders as child processes of the running `derma` binary.
pub struct Children;

impl Renderer for Children {
    fn render(&mut self, job: &RenderJob) -> Result<Rendered> {
        let failed = |what: String| Error::Invalid(format!("render {}: {what}", job.name));
        let exe = std::env::current_exe().map_err(|e| failed(e.to_string()))?;
        let exr = job.dir.join(format!("{}.exr", job.name));
        let json = job.dir.join(format!("{}.json", job.name));
        let mut cmd = Command::new(exe);
        cmd.arg("render").arg(job.scene);
        for s in job.sets {
            cmd.arg("--set").arg(s);
        }
        cmd.args(job.args)
            .arg("--out")
            .arg(job.dir.join(format!("{}.png", job.name)))
            .arg("--exr")
            .arg(&exr)
            .arg("--stats")
            .arg(&json)
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        let t = Instant::now();
        let o = cmd.output().map_err(|e| failed(e.to_string()))?;
        let wall_seconds = t.elapsed().as_secs_f64();
        if !o.status.success() {
            let err = String::from_utf8_lossy(&o.stderr);
            let line = err
                .lines()
                .rev()
                .find(|l| l.starts_with("error:"))
                .unwrap_or("no error line");
            return Err(failed(format!("failed: {line}")));
        }
        let text = std::fs::read_to_string(&json).map_err(|e| Error::io(&json, e))?;
        let sidecar =
            serde_json::from_str(&text).map_err(|e| failed(format!("{}: {e}", json.display())))?;
        Ok(Rendered {
            sidecar,
            exr,
            wall_seconds,
        })
    }
}
