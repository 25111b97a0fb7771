//! Tensor rows of the parity table: max abs and scaled differences against a bound.

use burn::tensor::Tensor;

use super::golden::HostTensor;

/// One compared tensor.
#[derive(Debug, Clone)]
pub struct Row {
    /// What was compared (golden name, and the input it was fed if not end to end).
    pub name: String,
    /// Golden shape.
    pub shape: Vec<usize>,
    /// Max absolute difference.
    pub max_abs: f32,
    /// Max of `|Δ| / max(1, |ref|)`.
    pub max_scaled: f32,
    /// The golden README's tolerance.
    pub tol: f32,
    /// The bound asserted (the README's unless loosened, see [`super::E2E_TOL`]).
    pub bound: f32,
    /// Why it failed outright (shape mismatch, NaN), if it did.
    pub problem: Option<String>,
}

impl Row {
    /// Within the README tolerance.
    pub fn readme_ok(&self) -> bool {
        self.problem.is_none() && self.max_scaled <= self.tol
    }

    /// Within the asserted bound.
    pub fn ok(&self) -> bool {
        self.problem.is_none() && self.max_scaled <= self.bound
    }

    /// The row asserted at the end-to-end bound.
    pub fn e2e(mut self) -> Self {
        self.bound = super::E2E_TOL.max(self.tol);
        self
    }
}

/// Compares host values with a golden tensor.
pub fn compare_values(
    name: &str,
    shape: &[usize],
    got: &[f32],
    want: &HostTensor,
    tol: f32,
) -> Row {
    let mut row = Row {
        name: name.to_string(),
        shape: want.shape.clone(),
        max_abs: 0.0,
        max_scaled: 0.0,
        tol,
        bound: tol,
        problem: None,
    };
    if shape.iter().product::<usize>() != want.shape.iter().product::<usize>()
        || got.len() != want.f32s.len()
    {
        row.problem = Some(format!("shape {shape:?} vs golden {:?}", want.shape));
        return row;
    }
    for (g, w) in got.iter().zip(&want.f32s) {
        let d = (g - w).abs();
        if d.is_nan() {
            row.problem = Some("NaN".into());
            row.max_scaled = f32::INFINITY;
            return row;
        }
        row.max_abs = row.max_abs.max(d);
        row.max_scaled = row.max_scaled.max(d / w.abs().max(1.0));
    }
    row
}

/// Compares a device tensor with a golden tensor.
pub fn compare<const D: usize>(name: &str, got: &Tensor<D>, want: &HostTensor, tol: f32) -> Row {
    let dims = got.dims().to_vec();
    let values = got.to_data().try_to_vec::<f32>().unwrap_or_default();
    compare_values(name, &dims, &values, want, tol)
}

/// Prints the table.
pub fn print_rows(rows: &[Row]) {
    println!(
        "{:<36} {:<18} {:>10} {:>10} {:>7} {:>7} readme ok",
        "tensor", "shape", "max|Δ|", "|Δ|/ref", "tol", "bound"
    );
    for r in rows {
        let yn = |b: bool| if b { "yes" } else { "NO" };
        println!(
            "{:<36} {:<18} {:>10.3e} {:>10.3e} {:>7.0e} {:>7.0e} {:<6} {}{}",
            r.name,
            format!("{:?}", r.shape),
            r.max_abs,
            r.max_scaled,
            r.tol,
            r.bound,
            yn(r.readme_ok()),
            yn(r.ok()),
            r.problem
                .as_ref()
                .map(|p| format!("  ({p})"))
                .unwrap_or_default()
        );
    }
}
