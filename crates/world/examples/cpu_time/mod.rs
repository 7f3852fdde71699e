//! Process CPU time for the timing examples (included by path by the world and plan
//! examples; not an example itself).

/// Process CPU time (user + system, all threads) in seconds, from /proc/self/stat (Linux).
pub fn cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = s.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    let field = |i: usize| f.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(0.0);
    (field(11) + field(12)) / 100.0 // USER_HZ
}

/// CPU time of the calling thread in seconds at nanosecond resolution, from
/// /proc/thread-self/schedstat (Linux; 0 elsewhere): fine enough to time one call.
#[allow(dead_code)]
pub fn thread_cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(0.0, |ns| ns * 1e-9)
}

/// Median and minimum of a sample (ms from seconds), the sample sorted in place.
#[allow(dead_code)]
pub fn median_min_ms(x: &mut [f64]) -> (f64, f64) {
    x.sort_by(f64::total_cmp);
    (x[x.len() / 2] * 1e3, x[0] * 1e3)
}

/// The host's own baseline for the timings beside it: the thread-CPU time (ms, the fastest
/// of 5) of a fixed dependent integer loop (20 M steps of a 64-bit xorshift), so that
/// figures from different sessions or drifting minutes can be compared.
#[allow(dead_code)]
pub fn baseline_ms() -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t0 = thread_cpu_seconds();
        let mut x = std::hint::black_box(1u64);
        for _ in 0..20_000_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
        }
        std::hint::black_box(x);
        best = best.min(thread_cpu_seconds() - t0);
    }
    best * 1e3
}
