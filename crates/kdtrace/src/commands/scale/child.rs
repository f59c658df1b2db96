//! One measurement in a child process: the `kdtrace` binary itself, run with a subcommand
//! that prints one JSON object, under a hard time limit. A child that exits non-zero, dies of
//! a signal, prints no JSON or outlives its limit comes back as such, never as a hang: its
//! pipes are drained on threads of their own (a full pipe cannot block it) and it is killed
//! at the deadline.

use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// How a child ended.
#[derive(Clone, Debug)]
pub enum Outcome {
    /// It exited successfully and printed this JSON object (its last line of stdout).
    Done(serde_json::Value),
    /// It failed: why, in one line.
    Failed(String),
    /// It was killed at the deadline, after this many seconds.
    TimedOut(f64),
}

/// Runs `exe args…` with the extra environment `env`, killing it after `timeout`.
pub fn run(exe: &Path, args: &[String], env: &[(&str, String)], timeout: Duration) -> Outcome {
    let mut cmd = Command::new(exe);
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for (k, v) in env {
        cmd.env(k, v);
    }
    let mut child = match cmd.spawn() {
        Ok(c) => c,
        Err(e) => return Outcome::Failed(format!("cannot start {}: {e}", exe.display())),
    };
    let drain = |pipe: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut bytes = Vec::new();
            if let Some(mut p) = pipe {
                // A read error only loses output; the exit status still tells what happened.
                let _ = p.read_to_end(&mut bytes);
            }
            String::from_utf8_lossy(&bytes).into_owned()
        })
    };
    let out = drain(
        child
            .stdout
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );
    let err = drain(
        child
            .stderr
            .take()
            .map(|p| Box::new(p) as Box<dyn Read + Send>),
    );

    let start = Instant::now();
    let mut poll = Duration::from_millis(1);
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break status,
            Ok(None) => {}
            Err(e) => {
                let _ = child.kill();
                let _ = child.wait();
                return Outcome::Failed(format!("cannot wait for the child: {e}"));
            }
        }
        if start.elapsed() >= timeout {
            // Killing a child that has just exited fails harmlessly; wait reaps it either way.
            let _ = child.kill();
            let _ = child.wait();
            // The readers are left to finish on their own: a process the child started
            // could hold its pipes open long after it is gone.
            return Outcome::TimedOut(start.elapsed().as_secs_f64());
        }
        std::thread::sleep(poll);
        poll = (poll * 2).min(Duration::from_millis(50));
    };
    let stdout = out.join().unwrap_or_default();
    let stderr = err.join().unwrap_or_default();
    if !status.success() {
        return Outcome::Failed(failure(status, &stderr));
    }
    match stdout.lines().rev().find(|l| !l.trim().is_empty()) {
        Some(line) => match serde_json::from_str(line) {
            Ok(v) => Outcome::Done(v),
            Err(e) => Outcome::Failed(format!("printed no JSON ({e}): {line:.200}")),
        },
        None => Outcome::Failed("printed nothing".to_string()),
    }
}

/// Why a child failed, in one line: its last line of stderr, or the signal that killed it.
fn failure(status: std::process::ExitStatus, stderr: &str) -> String {
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        if let Some(sig) = status.signal() {
            let hint = if sig == 9 { " (out of memory?)" } else { "" };
            return format!("killed by signal {sig}{hint}");
        }
    }
    let last = stderr.lines().rev().find(|l| !l.trim().is_empty());
    match last {
        Some(l) => l.trim().trim_start_matches("kdtrace: error: ").to_string(),
        None => format!("exited with {status}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sh(script: &str, timeout_ms: u64) -> Outcome {
        run(
            Path::new("/bin/sh"),
            &["-c".to_string(), script.to_string()],
            &[("KDTRACE_TEST", "x".to_string())],
            Duration::from_millis(timeout_ms),
        )
    }

    #[test]
    fn json_failures_and_timeouts_are_told_apart() {
        if !Path::new("/bin/sh").exists() {
            println!("test skipped: no /bin/sh");
            return;
        }
        match sh(
            "echo progress; echo '{\"a\": 1, \"e\": \"'$KDTRACE_TEST'\"}'",
            10_000,
        ) {
            Outcome::Done(v) => {
                assert_eq!(v["a"], 1);
                assert_eq!(v["e"], "x");
            }
            other => panic!("{other:?}"),
        }
        match sh(
            "echo 'kdtrace: error: bad.ply: no faces' >&2; exit 1",
            10_000,
        ) {
            Outcome::Failed(why) => assert_eq!(why, "bad.ply: no faces"),
            other => panic!("{other:?}"),
        }
        match sh("echo not json", 10_000) {
            Outcome::Failed(why) => assert!(why.contains("no JSON"), "{why}"),
            other => panic!("{other:?}"),
        }
        match sh("kill -9 $$", 10_000) {
            Outcome::Failed(why) => assert!(why.contains("signal 9"), "{why}"),
            other => panic!("{other:?}"),
        }
        // A child that would print a lot and then sleep for a minute is killed in time.
        let start = Instant::now();
        match sh("head -c 1000000 /dev/zero; sleep 3 & exec sleep 60", 300) {
            Outcome::TimedOut(s) => assert!(s < 10.0, "{s}"),
            other => panic!("{other:?}"),
        }
        assert!(start.elapsed() < Duration::from_secs(10));
    }
}
