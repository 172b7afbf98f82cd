//! The statistics of the tables: Student's t intervals, per-object finals,
//! means and paired ratios.

use activetouch_policies::fit::PolicyReport;
use std::collections::BTreeMap;

/// Two-sided 97.5% quantile of Student's t with `df` degrees of freedom
/// (exact table up to 30, then the normal approximation's expansion).
pub fn t_quantile_975(df: usize) -> f64 {
    const TABLE: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
        2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
        2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::NAN,
        1..=30 => TABLE[df - 1],
        _ => {
            // Cornish-Fisher expansion around z = 1.95996.
            let z = 1.959_964f64;
            let n = df as f64;
            z + (z.powi(3) + z) / (4.0 * n)
                + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * n * n)
        }
    }
}

/// The mean of `values` and the half-width of its 95% confidence interval,
/// t_{n−1, 0.975} · s / √n (s the sample standard deviation): the
/// interval for a mean over test objects, each object one sample.
pub fn confidence(values: &[f64]) -> (f64, f64) {
    let (mean, std) = mean_std(values);
    let n = values.len();
    if n < 2 {
        return (mean, f64::NAN);
    }
    (mean, t_quantile_975(n - 1) * std / (n as f64).sqrt())
}

/// Per test object, its CD after 5 actions as % of its initial CD,
/// averaged over the runs (seeds) of one cell: object id → %.
pub(crate) fn per_object_final(reports: &[&PolicyReport]) -> Option<BTreeMap<u64, f64>> {
    let mut sums: BTreeMap<u64, (f64, usize)> = BTreeMap::new();
    for p in reports {
        if p.episodes.is_empty() {
            return None;
        }
        for e in &p.episodes {
            let (Some(&first), Some(&last)) = (e.chamfer.first(), e.chamfer.last()) else {
                continue;
            };
            if first > 0.0 && first.is_finite() && last.is_finite() {
                let entry = sums.entry(e.object).or_insert((0.0, 0));
                entry.0 += 100.0 * last / first;
                entry.1 += 1;
            }
        }
    }
    Some(
        sums.into_iter()
            .map(|(o, (s, n))| (o, s / n as f64))
            .collect(),
    )
}

pub(crate) fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n.max(1.0);
    let var = if v.len() > 1 {
        v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (mean, var.sqrt())
}

/// The mean over objects of 100·a_k / b_k, k = 0..: paired per-object
/// curves of two models on the same objects.
pub fn ratio_to(a: &[Vec<f64>], b: &[Vec<f64>]) -> Vec<f64> {
    let len = a.iter().chain(b).map(|c| c.len()).min().unwrap_or(0);
    let pairs: Vec<(&Vec<f64>, &Vec<f64>)> = a
        .iter()
        .zip(b)
        .filter(|(_, y)| y.iter().take(len).all(|&v| v.is_finite() && v > 0.0))
        .collect();
    (0..len)
        .map(|k| pairs.iter().map(|(x, y)| 100.0 * x[k] / y[k]).sum::<f64>() / pairs.len() as f64)
        .collect()
}

/// Pearson's correlation coefficient of paired samples (NaN for fewer than
/// two pairs or a constant sample).
pub fn pearson(x: &[f64], y: &[f64]) -> f64 {
    activetouch_recon::train::pearson(x, y).unwrap_or(f64::NAN)
}
