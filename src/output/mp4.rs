//! The MP4 of a movie's frames, made by ffmpeg (when it is on the PATH)
//! within a time limit, through a temporary file renamed into place.

use crate::error::{Error, Result};
use crate::output::plan::Kind;
use std::path::{Path, PathBuf};

/// Encode the PNG frames matching `pattern` into `mp4` with ffmpeg (H.264,
/// yuv420p, even sides), through a temporary file renamed into place; or,
/// without ffmpeg on the PATH, print the command. Returns whether it made
/// the MP4.
pub fn make_mp4(
    pattern: &Path,
    mp4: &Path,
    fps: f64,
    inputs: &[PathBuf],
    limit: std::time::Duration,
    announce: bool,
) -> Result<bool> {
    let plan = crate::output::plan::OutputPlan::new(&[("--mp4", mp4, Kind::Mp4)], inputs, std::process::id() as u64)?;
    let tmp = plan.tmp("--mp4").expect("planned").to_path_buf();
    let args: Vec<String> = vec![
        "-y".into(),
        "-loglevel".into(),
        "error".into(),
        "-framerate".into(),
        format!("{fps}"),
        "-i".into(),
        pattern.display().to_string(),
        "-vf".into(),
        "pad=ceil(iw/2)*2:ceil(ih/2)*2".into(),
        "-c:v".into(),
        "libx264".into(),
        "-pix_fmt".into(),
        "yuv420p".into(),
        "-f".into(),
        "mp4".into(),
    ];
    let found = std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).any(|d| d.join("ffmpeg").is_file()))
        .unwrap_or(false);
    if !found {
        plan.discard();
        eprintln!(
            "ffmpeg is not on the PATH; to make the MP4: ffmpeg {} {}",
            args.iter()
                .map(|a| if a.contains(['(', '*', ' ']) { format!("'{a}'") } else { a.clone() })
                .collect::<Vec<_>>()
                .join(" "),
            mp4.display()
        );
        return Ok(false);
    }
    crate::output::plan::temps::register(&tmp);
    // ffmpeg gets a time limit: a stuck encoder must not hold the job.
    let st =
        std::process::Command::new("ffmpeg").args(&args).arg(&tmp).stdin(std::process::Stdio::null()).spawn().and_then(
            |mut child| {
                let t = std::time::Instant::now();
                loop {
                    if let Some(st) = child.try_wait()? {
                        return Ok(st);
                    }
                    if t.elapsed() > limit {
                        let _ = child.kill();
                        let _ = child.wait();
                        return Err(std::io::Error::other(format!(
                            "ffmpeg was still encoding after {} s and was stopped",
                            limit.as_secs()
                        )));
                    }
                    std::thread::sleep(std::time::Duration::from_millis(50));
                }
            },
        );
    match st {
        Ok(s) if s.success() => {
            plan.commit()?;
            if announce {
                eprintln!("wrote {}", mp4.display());
            }
            Ok(true)
        }
        Ok(s) => {
            plan.discard();
            Err(Error::invalid(format!("ffmpeg failed ({s}) making {}", mp4.display())))
        }
        Err(e) => {
            plan.discard();
            Err(Error::invalid(format!("cannot run ffmpeg: {e}")))
        }
    }
}
