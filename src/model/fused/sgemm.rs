//! The one gemm call shape every fused kernel makes: row-major operands (unit column stride)
//! with their row strides, single-threaded (the kernels split the work into parallel blocks
//! themselves), overwriting or accumulating into the destination.

/// `dst = lhs · rhs`, or `dst += lhs · rhs` with `accumulate`; `dst` is `m × n`, `lhs`
/// `m × k`, `rhs` `k × n`, each row-major with the given row stride.
///
/// # Safety
/// Each pointer addresses its whole block at its row stride, and `dst` overlaps neither input.
#[allow(clippy::too_many_arguments)]
pub unsafe fn sgemm(
    [m, n, k]: [usize; 3],
    dst: *mut f32,
    dst_rs: usize,
    accumulate: bool,
    lhs: *const f32,
    lhs_rs: usize,
    rhs: *const f32,
    rhs_rs: usize,
) {
    // SAFETY: forwarded from the caller's contract.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_rs as isize,
            accumulate,
            lhs,
            1,
            lhs_rs as isize,
            rhs,
            1,
            rhs_rs as isize,
            if accumulate { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}
