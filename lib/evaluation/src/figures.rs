//! The report's figures: Figure 1 (random and greedy curves per setting,
//! plotters), Figure 3 (action distributions on the sphere as UV heat maps,
//! the camera-visible half marked) and Figure 4 (target and predicted
//! shapes after 5 actions of a policy, ray-cast with the dataset's vision
//! renderer).

use std::path::Path;

use activetouch_recon::data::{Instance, load_object};

use activetouch_geometry::actions::paper_actions;
use activetouch_recon::train::{Predictor, load_run};
use activetouch_rendering::raycast::RayCaster;
use activetouch_rendering::sheet::{contact_sheet, write_png};
use activetouch_rendering::vision::{RgbImage, VisionSetup};
use activetouch_shards::Dataset;
use activetouch_training::burn::tensor::Device;
use anyhow::{Context, Result, anyhow};
use plotters::prelude::*;

use activetouch_policies::policy::PolicyKind;
use activetouch_recon::model::Setting;

use crate::{Results, Runs};

/// What the figures show, for the report.
pub const LEGEND: &str = "Figure 1: mean CD after 0..5 actions as % of the initial CD, random actions (blue) and the greedy oracle (red), one panel per setting. \
Figure 2: test objects (orange) and their nearest neighbours in the autoencoder's latent space (grey-blue). \
Figure 3: how often each of the 50 actions was taken on the test split, on the action sphere unrolled by azimuth (x, 0..360°) and polar angle (y, 0..180° from +z); \
orange tint = the half of the sphere the vision camera sees, blue = the hidden half; brighter = more often; one row per policy in the order of the policy table. \
Figure 4: test objects (ground truth, left) and the prediction after the policy's 5 actions (right).\n";

/// Writes every figure the runs allow into `out`; returns their names.
pub fn write_all(
    out: &Path,
    runs: &Runs,
    results: &Results,
    figure_policy: Option<PolicyKind>,
    device: &Device,
) -> Result<Vec<String>> {
    let mut written = Vec::new();
    if !results.random.is_empty() {
        let name = "figure1_curves.png".to_string();
        curves(&out.join(&name), results)?;
        written.push(name);
    }
    // Figure 2 as train-ae drew it (test objects and their nearest
    // neighbours in latent space).
    for (setting, (dir, _)) in &runs.autoencoders {
        let drawn = dir.join("latent_neighbours.png");
        if drawn.exists() {
            let name = format!("figure2_neighbours_{setting}.png");
            std::fs::copy(&drawn, out.join(&name))
                .with_context(|| format!("cannot copy {}", drawn.display()))?;
            written.push(name);
        }
    }
    for setting in Setting::ALL {
        let cells: Vec<(PolicyKind, &[u64])> = runs
            .policies
            .iter()
            .filter(|(_, p)| p.setting == setting)
            .map(|(_, p)| (p.policy, p.test.action_counts.as_slice()))
            .collect();
        if cells.is_empty() {
            continue;
        }
        let mut ordered = cells.clone();
        ordered.sort_by_key(|(p, _)| PolicyKind::TABLE_ORDER.iter().position(|q| q == p));
        ordered.dedup_by_key(|(p, _)| *p);
        let name = format!("figure3_actions_{setting}.png");
        let images: Vec<RgbImage> = ordered.iter().map(|(_, c)| action_map(c)).collect();
        write_png(&out.join(&name), &contact_sheet(&images, 1, 6))
            .with_context(|| format!("cannot write {}", out.join(&name).display()))?;
        written.push(name);
    }
    if let Some(dataset) = &runs.dataset {
        let dataset = Dataset::open(dataset)?;
        let wanted = figure_policy.unwrap_or(PolicyKind::DdqnL);
        let chosen = runs
            .policies
            .iter()
            .find(|(_, p)| p.policy == wanted)
            .or_else(|| {
                runs.policies
                    .iter()
                    .find(|(_, p)| p.policy == PolicyKind::Oracle)
            })
            .or_else(|| runs.policies.first());
        if let Some((_, policy)) = chosen
            && let Some((recon, _)) = runs.recon.get(&policy.setting)
        {
            let name = format!(
                "figure4_shapes_{}_{}.png",
                policy.policy.name(),
                policy.setting
            );
            shapes(&out.join(&name), &dataset, recon, policy, device)?;
            written.push(name);
        }
    }
    Ok(written)
}

/// Figure 1: one panel per setting, random and greedy curves.
fn curves(path: &Path, results: &Results) -> Result<()> {
    activetouch_training::plot::register_font();
    let settings: Vec<Setting> = Setting::ALL
        .into_iter()
        .filter(|s| results.random.contains_key(s))
        .collect();
    let root = BitMapBackend::new(path, (400 * settings.len() as u32, 340)).into_drawing_area();
    let err = |e: &dyn std::fmt::Display| anyhow!("{}: {e}", path.display());
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let panels = root.split_evenly((1, settings.len()));
    for (panel, setting) in panels.iter().zip(&settings) {
        let mut series = vec![("random", BLUE, &results.random[setting])];
        if let Some(g) = results.greedy.get(setting) {
            series.push(("greedy", RED, g));
        }
        let lo = series
            .iter()
            .flat_map(|(_, _, v)| v.iter().copied())
            .fold(100.0f64, f64::min);
        let mut chart = ChartBuilder::on(panel)
            .caption(setting.label(), ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(0f64..5f64, (lo - 5.0).max(0.0)..102f64)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("actions")
            .y_desc("% of initial CD")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|e| err(&e))?;
        let lines = series.into_iter().map(|(name, color, values)| {
            let points = values.iter().enumerate().map(|(i, v)| (i as f64, *v));
            (name, color, points.collect())
        });
        activetouch_training::plot::labelled_lines(&mut chart, lines, 12, &err)?;
    }
    root.present().map_err(|e| err(&e))
}

/// Figure 3's panel of one policy: a 360 × 180 UV map of the action
/// sphere; each pixel takes the count of its nearest action (normalised by
/// the policy's largest count), tinted orange where the vision camera sees
/// the sphere and blue where it does not.
pub fn action_map(counts: &[u64]) -> RgbImage {
    let (w, h) = (360usize, 180usize);
    let actions = paper_actions();
    let camera = VisionSetup::default().pose.translation.vector.normalize();
    let max = counts.iter().copied().max().unwrap_or(0).max(1) as f32;
    let mut rgb = vec![0u8; w * h * 3];
    for y in 0..h {
        let polar = (y as f32 + 0.5) / h as f32 * std::f32::consts::PI;
        for x in 0..w {
            let azimuth = (x as f32 + 0.5) / w as f32 * std::f32::consts::TAU;
            let d = nalgebra::Vector3::new(
                polar.sin() * azimuth.cos(),
                polar.sin() * azimuth.sin(),
                polar.cos(),
            );
            let nearest = actions
                .iter()
                .max_by(|a, b| a.direction.dot(&d).total_cmp(&b.direction.dot(&d)))
                .expect("50 actions");
            let intensity = counts.get(nearest.index).copied().unwrap_or(0) as f32 / max;
            let tint = if d.dot(&camera) > 0.0 {
                [1.0, 0.55, 0.1]
            } else {
                [0.2, 0.45, 1.0]
            };
            let i = (y * w + x) * 3;
            for c in 0..3 {
                let v = tint[c] * (0.18 + 0.82 * intensity);
                rgb[i + c] = (v.clamp(0.0, 1.0) * 255.0) as u8;
            }
        }
    }
    RgbImage {
        width: w,
        height: h,
        rgb,
    }
}

/// Figure 4: for up to 4 test episodes of `policy`, the ground-truth mesh
/// and the reconstruction run's prediction after the episode's actions.
fn shapes(
    path: &Path,
    dataset: &Dataset,
    recon: &Path,
    policy: &activetouch_policies::fit::PolicyReport,
    device: &Device,
) -> Result<()> {
    let (config, model) = load_run(recon, device)?;
    let graph = config.graph();
    let setup = VisionSetup::whole_object();
    let mut images = Vec::new();
    for episode in policy.episodes.iter().take(4) {
        let object = load_object(dataset, episode.object, config.setting)?;
        let truth = dataset.object(episode.object)?.mesh;
        let predicted = Predictor::new(&model, &graph, config.setting, device)
            .meshes(
                std::slice::from_ref(&object),
                &[Instance {
                    object: 0,
                    actions: episode.actions.clone(),
                }],
            )
            .remove(0);
        images.push(RayCaster::new(&truth).vision(&setup, [0.95, 0.6, 0.25]));
        images.push(RayCaster::new(&predicted).vision(&setup, [0.6, 0.7, 0.85]));
    }
    if images.is_empty() {
        return Ok(());
    }
    write_png(path, &contact_sheet(&images, 2, 4))
        .with_context(|| format!("cannot write {}", path.display()))
}
