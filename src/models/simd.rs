//! SIMD for the host loops, chosen at run time and with no `unsafe` in hoi.
//!
//! [macerator] (already built for burn's CPU backends, so it costs no build
//! time) detects the widest level once (on x86-64 AVX-512, AVX2 + FMA, SSE4.2
//! or its scalar fallback; NEON on aarch64) and runs a [`WithSimd`]
//! operation inside a function compiled for that level; its safe
//! [`macerator::AutoArch::dispatch`] is the one door in. Every kernel here is
//! generic over the level `S` and `#[inline(always)]`, so it is compiled into
//! that function: a kernel left out of line would be built for baseline
//! x86-64 and call each vector instruction as a function.
//!
//! Loads and stores go through bytemuck (a `Vector` is plain old data), which
//! compiles to unaligned vector moves after its length check.

pub(crate) use macerator::{Scalar, Vector};

pub(crate) use macerator::{Simd, WithSimd};

/// Runs `op` at the widest SIMD level this CPU has.
#[inline]
pub(crate) fn dispatch<Op: WithSimd>(op: Op) -> Op::Output {
    macerator::AutoArch::new().dispatch(op)
}

/// c += a · b at the widest level, for a caller outside a dispatched
/// operation (a kernel inside one calls [`gemm_acc`]).
pub(crate) fn gemm(a: Mat, b: Mat, c: &mut [f32]) {
    struct Gemm<'a>(Mat<'a>, Mat<'a>, &'a mut [f32]);
    impl WithSimd for Gemm<'_> {
        type Output = ();
        #[inline(always)]
        fn with_simd<S: Simd>(self) {
            gemm_acc::<S>(self.0, self.1, self.2)
        }
    }
    dispatch(Gemm(a, b, c))
}

/// The f32 lanes of the level [`dispatch`] runs at (for layouts cut to it).
pub(crate) fn width() -> usize {
    struct Width;
    impl WithSimd for Width {
        type Output = usize;
        #[inline(always)]
        fn with_simd<S: Simd>(self) -> usize {
            lanes::<S>()
        }
    }
    dispatch(Width)
}

/// Lanes of an f32 vector at level `S` (16 for AVX-512, 8 for AVX2, 4 for
/// SSE4.2 and NEON, 2 for macerator's scalar fallback).
#[inline(always)]
pub(crate) fn lanes<S: Simd>() -> usize {
    S::lanes32()
}

/// The vector at the start of `s` (at least [`lanes`] long).
#[inline(always)]
pub(crate) fn load<S: Simd>(s: &[f32]) -> Vector<S, f32> {
    bytemuck::pod_read_unaligned(bytemuck::cast_slice(&s[..lanes::<S>()]))
}

/// Writes `v` to the start of `out` (at least [`lanes`] long).
#[inline(always)]
pub(crate) fn store<S: Simd>(v: Vector<S, f32>, out: &mut [f32]) {
    out[..lanes::<S>()].copy_from_slice(bytemuck::cast_slice(std::slice::from_ref(&v)));
}

/// A row-major matrix view: `rows` rows of `cols` values, each `stride` apart.
#[derive(Clone, Copy)]
pub(crate) struct Mat<'a> {
    pub data: &'a [f32],
    pub rows: usize,
    pub cols: usize,
    pub stride: usize,
}

impl<'a> Mat<'a> {
    /// A dense row-major matrix of `cols` columns.
    pub fn dense(data: &'a [f32], cols: usize) -> Self {
        Self {
            data,
            rows: data.len() / cols.max(1),
            cols,
            stride: cols,
        }
    }
}

/// c += a · b, with c dense row-major (`a.rows` × `b.cols`).
///
/// Tiles of up to six rows by two vectors stay in registers while the inner
/// dimension streams through (each loaded vector of `b` meets every row of
/// the tile), so that a graph's 3-6 nodes keep 6-12 independent multiply-add
/// chains in flight: a chain waits 4-5 cycles for its previous FMA, and two
/// FMAs issue per cycle. A single row (a matrix-vector product) takes four
/// vectors with even and odd inner indices summed apart, for eight chains.
/// Narrower strips and columns past the last whole vector take what is left.
#[inline(always)]
pub(crate) fn gemm_acc<S: Simd>(a: Mat, b: Mat, c: &mut [f32]) {
    debug_assert_eq!(a.cols, b.rows);
    debug_assert_eq!(c.len(), a.rows * b.cols);
    let l = lanes::<S>();
    let n = b.cols;
    let mut col = 0;
    if a.rows == 1 {
        while col + 4 * l <= n {
            row_tile::<S, 4>(a, b, c, col);
            col += 4 * l;
        }
        while col + l <= n {
            row_tile::<S, 1>(a, b, c, col);
            col += l;
        }
    }
    while col + 2 * l <= n {
        rows_of::<S, 2>(a, b, c, col);
        col += 2 * l;
    }
    while col + l <= n {
        rows_of::<S, 1>(a, b, c, col);
        col += l;
    }
    for col in col..n {
        for i in 0..a.rows {
            let mut acc = c[i * n + col];
            for p in 0..a.cols {
                acc += a.data[i * a.stride + p] * b.data[p * b.stride + col];
            }
            c[i * n + col] = acc;
        }
    }
}

/// One strip of `V` vectors of columns for every row of `a`: one tile where
/// there are at most six rows (a graph's nodes), else tiles of four until
/// 3-6 rows are left for the last.
#[inline(always)]
fn rows_of<S: Simd, const V: usize>(a: Mat, b: Mat, c: &mut [f32], col: usize) {
    let mut row = 0;
    while a.rows - row > 6 {
        tile::<S, 4, V>(a, b, c, row, col);
        row += 4;
    }
    match a.rows - row {
        6 => tile::<S, 6, V>(a, b, c, row, col),
        5 => tile::<S, 5, V>(a, b, c, row, col),
        4 => tile::<S, 4, V>(a, b, c, row, col),
        3 => tile::<S, 3, V>(a, b, c, row, col),
        2 => tile::<S, 2, V>(a, b, c, row, col),
        1 => tile::<S, 1, V>(a, b, c, row, col),
        _ => {}
    }
}

/// c[0, col..col+V·lanes] += a[0, :] · b[:, col..col+V·lanes] for a single
/// row, even and odd inner indices in separate accumulators.
#[inline(always)]
fn row_tile<S: Simd, const V: usize>(a: Mat, b: Mat, c: &mut [f32], col: usize) {
    let l = lanes::<S>();
    let x = &a.data[..a.cols];
    let mut acc = [[0f32.splat::<S>(); V]; 2];
    for (v, acc) in acc[0].iter_mut().enumerate() {
        *acc = load::<S>(&c[col + v * l..]);
    }
    let pairs = a.cols / 2;
    for p in 0..pairs {
        for (half, acc) in acc.iter_mut().enumerate() {
            let q = 2 * p + half;
            let b_row = &b.data[q * b.stride + col..][..V * l];
            let xq = x[q].splat::<S>();
            for (v, acc) in acc.iter_mut().enumerate() {
                *acc = xq.mul_add(load::<S>(&b_row[v * l..]), *acc);
            }
        }
    }
    if a.cols % 2 == 1 {
        let q = a.cols - 1;
        let b_row = &b.data[q * b.stride + col..][..V * l];
        let xq = x[q].splat::<S>();
        for (v, acc) in acc[0].iter_mut().enumerate() {
            *acc = xq.mul_add(load::<S>(&b_row[v * l..]), *acc);
        }
    }
    for v in 0..V {
        store::<S>(acc[0][v] + acc[1][v], &mut c[col + v * l..]);
    }
}

/// c[row..row+R, col..col+V·lanes] += a[row..row+R, :] · b[:, col..col+V·lanes].
#[inline(always)]
fn tile<S: Simd, const R: usize, const V: usize>(
    a: Mat,
    b: Mat,
    c: &mut [f32],
    row: usize,
    col: usize,
) {
    let l = lanes::<S>();
    let n = b.cols;
    let mut acc = [[0f32.splat::<S>(); V]; R];
    for (r, acc) in acc.iter_mut().enumerate() {
        for (v, acc) in acc.iter_mut().enumerate() {
            *acc = load::<S>(&c[(row + r) * n + col + v * l..]);
        }
    }
    let mut a_rows: [&[f32]; R] = [&[]; R];
    for (r, a_row) in a_rows.iter_mut().enumerate() {
        *a_row = &a.data[(row + r) * a.stride..][..a.cols];
    }
    for p in 0..a.cols {
        let b_row = &b.data[p * b.stride + col..][..V * l];
        let mut w = [0f32.splat::<S>(); V];
        for (v, w) in w.iter_mut().enumerate() {
            *w = load::<S>(&b_row[v * l..]);
        }
        for (acc, a_row) in acc.iter_mut().zip(&a_rows) {
            let x = a_row[p].splat::<S>();
            for (acc, w) in acc.iter_mut().zip(&w) {
                *acc = x.mul_add(*w, *acc);
            }
        }
    }
    for (r, acc) in acc.iter().enumerate() {
        for (v, acc) in acc.iter().enumerate() {
            store::<S>(*acc, &mut c[(row + r) * n + col + v * l..]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The kernel tests that [`every_x86_level_computes_as_this_one`] runs
    /// again on emulated CPUs: every test of the modules whose code runs
    /// inside [`dispatch`].
    #[cfg(target_arch = "x86_64")]
    const KERNEL_TESTS: [&str; 5] = [
        "models::simd::tests::",
        "models::fused_ops::tests::",
        "models::ecc::host::tests::",
        "models::ecc::fused::tests::",
        "models::gcn_gru::fused::tests::",
    ];

    /// The lanes the dispatch picked, checked against `HOI_SIMD_LANES` where
    /// [`every_x86_level_computes_as_this_one`] set it: the emulated CPU is
    /// the level it was meant to be.
    #[test]
    fn the_level_is_the_one_expected() {
        let lanes = width();
        match std::env::var("HOI_SIMD_LANES") {
            Ok(want) => assert_eq!(lanes.to_string(), want, "the level dispatched"),
            Err(_) => assert!([2, 4, 8, 16].contains(&lanes), "{lanes} lanes"),
        }
    }

    /// Robots run on other CPUs than the one CI has: the kernel tests run
    /// again under QEMU's user-mode emulator (Debian's qemu-user; its CPUID
    /// says what the model has, and macerator's run-time detection reads it)
    /// at each level below this machine's that the dispatch picks on x86-64:
    /// `qemu64` (no SSE4.2: macerator's scalar fallback, 2 lanes), `Nehalem`
    /// (SSE4.2, 4 lanes), `Haswell` (AVX2 + FMA, 8 lanes). AVX-512 (16 lanes)
    /// is not emulated by QEMU: it runs natively where the CPU has it. Under
    /// `CI` a missing emulator fails the test; elsewhere it is skipped with a
    /// note.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn every_x86_level_computes_as_this_one() {
        if std::env::var_os("HOI_SIMD_LANES").is_some() {
            return; // the emulated run of this very binary
        }
        let exe = std::env::current_exe().unwrap();
        for (cpu, lanes) in [("qemu64", 2), ("Nehalem", 4), ("Haswell", 8)] {
            let run = std::process::Command::new("qemu-x86_64")
                .args(["-cpu", cpu])
                .arg(&exe)
                .args(KERNEL_TESTS)
                .args(["--test-threads", "2"])
                .env("HOI_SIMD_LANES", lanes.to_string())
                .output();
            let out = match run {
                Ok(out) => out,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                    assert!(
                        std::env::var_os("CI").is_none(),
                        "qemu-x86_64 is missing (Debian: apt-get install qemu-user; scripts/test.sh installs it)"
                    );
                    eprintln!("skipped: no qemu-x86_64 to emulate other SIMD levels");
                    return;
                }
                Err(e) => panic!("qemu-x86_64: {e}"),
            };
            let text = String::from_utf8_lossy(&out.stdout);
            assert!(out.status.success(), "-cpu {cpu}: {text}");
            // Every kernel test ran (a renamed module would drop out quietly).
            let passed: usize = text
                .lines()
                .find_map(|l| l.strip_prefix("test result: ok. "))
                .and_then(|l| l.split(' ').next())
                .and_then(|n| n.parse().ok())
                .unwrap_or(0);
            assert!(passed >= 13, "-cpu {cpu}: {passed} tests ran: {text}");
        }
    }

    /// Every shape class the tiling distinguishes at 4, 8 or 16 lanes (1-11
    /// rows; strips of four, two and one vector and scalar tails; even and odd
    /// inner sizes; a strided `b`), against plain loops in f64. The tolerance is the worst case of f32 rounding over a sum of k + 1
    /// terms, fused or not: (k + 1) · 2⁻²⁴ · Σ|terms|.
    #[test]
    fn gemm_equals_plain_loops() {
        let mut seed = 7u32;
        let mut next = move || {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (seed >> 8) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0
        };
        for m in 1..=11 {
            for k in [1, 2, 5, 36, 37] {
                for n in [1, 3, 8, 16, 21, 24, 40, 48, 64, 67, 130] {
                    let stride = n + 5;
                    let a: Vec<f32> = (0..m * k).map(|_| next()).collect();
                    let b: Vec<f32> = (0..k * stride).map(|_| next()).collect();
                    let c0: Vec<f32> = (0..m * n).map(|_| next()).collect();
                    let mut c = c0.clone();
                    let bm = Mat {
                        data: &b,
                        rows: k,
                        cols: n,
                        stride,
                    };
                    gemm(Mat::dense(&a, k), bm, &mut c);
                    for i in 0..m {
                        for j in 0..n {
                            let e0 = c0[i * n + j] as f64;
                            let (mut e, mut mag) = (e0, e0.abs());
                            for p in 0..k {
                                let t = a[i * k + p] as f64 * b[p * stride + j] as f64;
                                e += t;
                                mag += t.abs();
                            }
                            let tol = (k + 1) as f64 * f64::from(f32::EPSILON) / 2.0 * mag;
                            let got = c[i * n + j] as f64;
                            assert!(
                                (got - e).abs() <= tol,
                                "{m}x{k}x{n} at ({i}, {j}): {got} vs {e}"
                            );
                        }
                    }
                }
            }
        }
    }
}
