//! The sweep's two clocks: wall time, and the CPU time of the process's threads, which a
//! busy machine inflates far less (time spent waiting for a core is not counted).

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
}

/// A reading of a [`Clock`].
#[derive(Clone, Copy, Debug)]
pub enum Reading {
    /// Of the wall clock.
    Wall(Instant),
    /// Of the process CPU clock, in nanoseconds.
    Cpu(u128),
}

impl Clock {
    /// The name `--clock` and the CSV use.
    pub fn name(self) -> &'static str {
        match self {
            Clock::Wall => "wall",
            Clock::Cpu => "cpu",
        }
    }

    /// The clock's time now.
    pub fn now(self) -> Reading {
        match self {
            Clock::Wall => Reading::Wall(Instant::now()),
            Clock::Cpu => Reading::Cpu(process_cpu_ns()),
        }
    }

    /// Milliseconds on this clock since `start` (taken with [`Clock::now`] of the same clock).
    pub fn ms_since(self, start: Reading) -> f64 {
        match start {
            Reading::Wall(t) => t.elapsed().as_secs_f64() * 1e3,
            Reading::Cpu(ns) => process_cpu_ns().saturating_sub(ns) as f64 / 1e6,
        }
    }
}

/// CPU time used so far by every thread of this process, in nanoseconds.
fn process_cpu_ns() -> u128 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec for the call's whole duration, and
    // CLOCK_PROCESS_CPUTIME_ID is a clock every POSIX system the crate builds for provides.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return 0;
    }
    ts.tv_sec as u128 * 1_000_000_000 + ts.tv_nsec as u128
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cpu_clock_counts_work_and_not_sleep() {
        let start = Clock::Cpu.now();
        // Busy until the CPU clock itself has advanced: no wall-clock bound to race.
        let mut x = 1u64;
        while Clock::Cpu.ms_since(start) < 5.0 {
            for _ in 0..10_000 {
                x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
            }
        }
        let busy = Clock::Cpu.ms_since(start);
        assert!(busy >= 5.0 && process_cpu_ns() > 0);
        let before = Clock::Cpu.now();
        let wall = Clock::Wall.now();
        std::thread::sleep(std::time::Duration::from_millis(50));
        let slept_cpu = Clock::Cpu.ms_since(before);
        let slept_wall = Clock::Wall.ms_since(wall);
        assert!(slept_wall >= 50.0, "{slept_wall}");
        assert!(
            slept_cpu < slept_wall / 2.0,
            "a sleep took {slept_cpu} ms of CPU"
        );
    }
}
