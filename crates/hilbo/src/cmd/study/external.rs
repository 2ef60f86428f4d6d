//! Proposals of the earlier studies' protocol from another program: the
//! `earlier-studies-external` variant of `hilbo study --proposer CMD`.
//!
//! The earlier studies ran BoTorch with fixed 2-minute windows. So that a
//! study can run that protocol with BoTorch itself on the very sessions
//! hilbo runs (the same members, breath streams and exploration design, so
//! the comparison is paired by member), the session asks a child process
//! for every setting. `CMD` is run with `sh -c`, once per session, and
//! speaks JSON lines on its stdin and stdout:
//!
//! ```text
//! hilbo -> {"request": "next" | "best", "seed": u64, "bounds": [[lo, hi], ...],
//!           "x": [[...], ...], "y": [...], "yvar": [...]}
//! CMD   -> {"x": [...]}
//! ```
//!
//! `x`, `y`, `yvar` are the settings measured so far, in the device's
//! units, with their least-squares estimates and variances (W, W^2).
//! `next` asks for the next setting to measure, `best` for the recommended
//! one at the end of the session. A reply that is not one JSON line with
//! `x` of the space's dimension, finite and inside the bounds (a tolerance
//! of 1e-9 of each range, then clipped), or a setting the device guard
//! would not accept, ends the study with an error naming the request; a
//! child that exits or stalls for more than [`REPLY_TIMEOUT`] does too.
//! `bench/peers/study_botorch.py` is such a program.

use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};

use hilbo_core::space::Space;

/// The longest the session waits for one reply.
pub(super) const REPLY_TIMEOUT: Duration = Duration::from_secs(600);

#[derive(Serialize)]
struct Request<'a> {
    request: &'a str,
    seed: u64,
    bounds: &'a [[f64; 2]],
    x: &'a [Vec<f64>],
    y: &'a [f64],
    yvar: &'a [f64],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Reply {
    x: Vec<f64>,
}

/// One session's child process and the evaluations told to it.
pub(super) struct ExternalProposer {
    command: String,
    child: Child,
    stdin: Option<ChildStdin>,
    lines: mpsc::Receiver<std::io::Result<String>>,
    seed: u64,
    x: Vec<Vec<f64>>,
    y: Vec<f64>,
    yvar: Vec<f64>,
}

impl ExternalProposer {
    /// Start `command` (with `sh -c`) for a session of seed `seed`.
    pub(super) fn spawn(command: &str, seed: u64) -> anyhow::Result<Self> {
        let mut child = Command::new("sh")
            .arg("-c")
            .arg(command)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting the proposer {command:?}"))?;
        let stdout = child.stdout.take().context("the proposer's stdout")?;
        let stdin = child.stdin.take();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Ok(Self {
            command: command.to_string(),
            child,
            stdin,
            lines,
            seed,
            x: Vec::new(),
            y: Vec::new(),
            yvar: Vec::new(),
        })
    }

    /// Tell the proposer one measured setting.
    pub(super) fn tell(&mut self, x: &[f64], mean: f64, variance: f64) {
        self.x.push(x.to_vec());
        self.y.push(mean);
        self.yvar.push(variance);
    }

    /// Ask for a setting (`"next"` or `"best"`) inside `space`, checked by
    /// `accept` (the device guard's projection; `None`: refused).
    pub(super) fn ask(
        &mut self,
        request: &str,
        space: &Space,
        accept: impl Fn(&[f64]) -> Option<Vec<f64>>,
    ) -> anyhow::Result<Vec<f64>> {
        let bounds: Vec<[f64; 2]> = space
            .parameters()
            .iter()
            .map(|p| [p.lower(), p.upper()])
            .collect();
        let line = serde_json::to_string(&Request {
            request,
            seed: self.seed,
            bounds: &bounds,
            x: &self.x,
            y: &self.y,
            yvar: &self.yvar,
        })?;
        let command = &self.command;
        let stdin = self.stdin.as_mut().context("the proposer's stdin")?;
        writeln!(stdin, "{line}")
            .and_then(|()| stdin.flush())
            .with_context(|| {
                format!("writing a {request:?} request to the proposer {command:?}")
            })?;
        let text = match self.lines.recv_timeout(REPLY_TIMEOUT) {
            Ok(Ok(text)) => text,
            Ok(Err(e)) => bail!("reading the proposer {command:?}: {e}"),
            Err(mpsc::RecvTimeoutError::Timeout) => bail!(
                "the proposer {command:?} sent no reply to a {request:?} request within {} s",
                REPLY_TIMEOUT.as_secs()
            ),
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                bail!("the proposer {command:?} exited before replying to a {request:?} request")
            }
        };
        let reply: Reply = serde_json::from_str(&text).with_context(|| {
            format!(
                "the proposer {command:?} replied {:?} to a {request:?} request; expected {{\"x\": [...]}}",
                truncate(&text)
            )
        })?;
        if reply.x.len() != bounds.len() {
            bail!(
                "the proposer {command:?} proposed {} values for {} parameters",
                reply.x.len(),
                bounds.len()
            );
        }
        let mut x = Vec::with_capacity(reply.x.len());
        for (v, [lo, hi]) in reply.x.iter().zip(&bounds) {
            let tol = 1e-9 * (hi - lo);
            if !(v.is_finite() && *v >= lo - tol && *v <= hi + tol) {
                bail!(
                    "the proposer {command:?} proposed {:?}, outside the bounds {bounds:?}",
                    reply.x
                );
            }
            x.push(v.clamp(*lo, *hi));
        }
        accept(&x).with_context(|| {
            format!("the proposer {command:?} proposed {x:?}, which the device guard refuses")
        })
    }
}

impl Drop for ExternalProposer {
    fn drop(&mut self) {
        // Closing stdin asks the child to exit; it is killed if it does not.
        self.stdin.take();
        for _ in 0..50 {
            if matches!(self.child.try_wait(), Ok(Some(_))) {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn truncate(text: &str) -> String {
    text.chars().take(200).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn space() -> Space {
        Space::from_bounds(&[(0.0, 1.0), (10.0, 20.0)]).unwrap()
    }

    fn ask(script: &str) -> anyhow::Result<Vec<f64>> {
        let mut p = ExternalProposer::spawn(script, 7)?;
        p.tell(&[0.5, 15.0], 300.0, 25.0);
        p.ask("next", &space(), |x| Some(x.to_vec()))
    }

    #[test]
    fn a_reply_inside_the_bounds_is_the_proposal() {
        // The script echoes a fixed reply after reading the request, and
        // checks the request carries the observation.
        let x = ask(r#"read l; case "$l" in *'"y":[300.0]'*) echo '{"x": [0.25, 12.5]}';; esac"#)
            .unwrap();
        assert_eq!(x, vec![0.25, 12.5]);
    }

    #[test]
    fn bad_replies_are_errors_naming_the_problem() {
        let e = ask(r#"read l; echo '{"x": [0.25, 25.0]}'"#).unwrap_err();
        assert!(format!("{e:#}").contains("outside the bounds"), "{e:#}");
        let e = ask(r#"read l; echo '{"x": [0.25]}'"#).unwrap_err();
        assert!(
            format!("{e:#}").contains("1 values for 2 parameters"),
            "{e:#}"
        );
        let e = ask(r#"read l; echo 'nonsense'"#).unwrap_err();
        assert!(format!("{e:#}").contains("expected"), "{e:#}");
        let e = ask(r#"read l; echo '{"x": [NaN, 12]}'"#).unwrap_err();
        assert!(format!("{e:#}").contains("replied"), "{e:#}");
        let e = ask("read l; exit 0").unwrap_err();
        assert!(format!("{e:#}").contains("exited before replying"), "{e:#}");
    }

    #[test]
    fn a_setting_the_guard_refuses_is_an_error() {
        let mut p = ExternalProposer::spawn(r#"read l; echo '{"x": [0.25, 12.5]}'"#, 1).unwrap();
        let e = p.ask("best", &space(), |_| None).unwrap_err();
        assert!(format!("{e:#}").contains("device guard refuses"), "{e:#}");
    }
}
