//! The sweep's two clocks: wall time, and the CPU time of the process's threads, which a
//! busy machine inflates far less (time spent waiting for a core is not counted). The CPU
//! clock is POSIX's `CLOCK_PROCESS_CPUTIME_ID`; elsewhere [`Clock::resolve`] falls back to the
//! wall clock with a warning.

use std::time::Instant;

/// Which clock a sweep times builds and renders with (`--clock`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Clock {
    /// Wall time: what a user waits.
    #[default]
    Wall,
    /// CPU time of all the process's threads, added up: the work done, whatever else the
    /// machine runs. On `n` busy threads it runs `n` times as fast as the wall clock.
    Cpu,
    /// CPU time of the calling thread alone (`calibrate`'s one-thread ray timings, which the
    /// pool's idle threads must not add to). Not offered by `--clock`.
    #[value(skip)]
    Thread,
}

/// A reading of a [`Clock`].
#[derive(Clone, Copy, Debug)]
pub enum Reading {
    /// Of the wall clock.
    Wall(Instant),
    /// Of the process CPU clock, in nanoseconds.
    Cpu(u128),
    /// Of the calling thread's CPU clock, in nanoseconds.
    Thread(u128),
}

impl Clock {
    /// The name `--clock` and the CSV use.
    pub fn name(self) -> &'static str {
        match self {
            Clock::Wall => "wall",
            Clock::Cpu => "cpu",
            Clock::Thread => "thread",
        }
    }

    /// The clock this system can give for `self`: itself, except the CPU clock where there is
    /// no POSIX process clock, which falls back to the wall clock and says so on stderr.
    /// Commands call this once, so that what they print and write names the clock used.
    pub fn resolve(self) -> Clock {
        if self != Clock::Wall && !cfg!(unix) {
            eprintln!(
                "warning: the CPU clock needs POSIX's CPU-time clocks; timing on the wall clock"
            );
            return Clock::Wall;
        }
        self
    }

    /// The clock's time now (the wall clock's, for a CPU clock this system lacks).
    pub fn now(self) -> Reading {
        match self {
            Clock::Cpu if cfg!(unix) => Reading::Cpu(process_cpu_ns()),
            Clock::Thread if cfg!(unix) => Reading::Thread(thread_cpu_ns()),
            _ => Reading::Wall(Instant::now()),
        }
    }

    /// Milliseconds on this clock since `start` (taken with [`Clock::now`] of the same clock).
    pub fn ms_since(self, start: Reading) -> f64 {
        match start {
            Reading::Wall(t) => t.elapsed().as_secs_f64() * 1e3,
            Reading::Cpu(ns) => process_cpu_ns().saturating_sub(ns) as f64 / 1e6,
            Reading::Thread(ns) => thread_cpu_ns().saturating_sub(ns) as f64 / 1e6,
        }
    }
}

/// CPU time used so far by every thread of this process, in nanoseconds.
#[cfg(unix)]
fn process_cpu_ns() -> u128 {
    cpu_clock_ns(libc::CLOCK_PROCESS_CPUTIME_ID)
}

/// CPU time used so far by the calling thread, in nanoseconds.
#[cfg(unix)]
fn thread_cpu_ns() -> u128 {
    cpu_clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

// No CPU-time clocks here: `Clock::now` reads the wall clock instead and never gets here.
#[cfg(not(unix))]
fn process_cpu_ns() -> u128 {
    0
}

#[cfg(not(unix))]
fn thread_cpu_ns() -> u128 {
    0
}

/// The reading of one of POSIX's CPU-time clocks, in nanoseconds (0 if the call fails).
#[cfg(unix)]
fn cpu_clock_ns(clock: libc::clockid_t) -> u128 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the call's whole duration, and both
    // clocks passed here (process and thread CPU time) are ones POSIX systems provide.
    let rc = unsafe { libc::clock_gettime(clock, &mut ts) };
    if rc != 0 {
        return 0;
    }
    ts.tv_sec as u128 * 1_000_000_000 + ts.tv_nsec as u128
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cpu_clock_resolves_to_itself_on_posix_and_to_the_wall_clock_elsewhere() {
        let expected = if cfg!(unix) { Clock::Cpu } else { Clock::Wall };
        assert_eq!(Clock::Cpu.resolve(), expected);
        assert_eq!(Clock::Wall.resolve(), Clock::Wall);
        // A reading of the resolved clock measures time that passes.
        let clock = Clock::Cpu.resolve();
        let start = clock.now();
        spin_for_ms(clock, 5.0);
        assert!(clock.ms_since(start) >= 5.0);
    }

    /// Spins until `clock` says `ms` have passed.
    fn spin_for_ms(clock: Clock, ms: f64) {
        let start = clock.now();
        let mut x = 1u64;
        while clock.ms_since(start) < ms {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
    }

    /// Spins until this thread has used `ms` of CPU by its own clock.
    #[cfg(unix)]
    fn spin_for_cpu_ms(ms: u128) {
        let start = thread_cpu_ns();
        let mut x = 1u64;
        while thread_cpu_ns() - start < ms * 1_000_000 {
            for _ in 0..10_000 {
                x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
            }
        }
    }

    // The process clock must add up the work of every thread (the sweep's renders run on the
    // rayon pool, not on the thread that reads the clock). Other tests run in this process at
    // the same time and can only add to the count, so the bound below cannot fail spuriously;
    // a clock of the calling thread alone, which sleeps in `join`, would fail it.
    #[cfg(unix)]
    #[test]
    fn the_cpu_clock_counts_the_work_of_every_thread() {
        let start = Clock::Cpu.now();
        let workers: Vec<_> = (0..2)
            .map(|_| std::thread::spawn(|| spin_for_cpu_ms(30)))
            .collect();
        for w in workers {
            w.join().unwrap();
        }
        let cpu = Clock::Cpu.ms_since(start);
        assert!(
            cpu >= 60.0,
            "two threads' 30 ms each counted as {cpu} ms of CPU"
        );
        assert!(process_cpu_ns() > 0);
    }

    // The thread clock counts the calling thread alone: a worker's spin while this thread
    // waits in `join` is not its time.
    #[cfg(unix)]
    #[test]
    fn the_thread_clock_leaves_out_other_threads() {
        let start = Clock::Thread.now();
        std::thread::spawn(|| spin_for_cpu_ms(40)).join().unwrap();
        let own = Clock::Thread.ms_since(start);
        assert!(own < 20.0, "a joined worker's 40 ms counted as {own} ms");
        let start = Clock::Thread.now();
        spin_for_cpu_ms(10);
        assert!(Clock::Thread.ms_since(start) >= 10.0);
    }
}
