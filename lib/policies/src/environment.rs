//! The environment over shards: an episode is one object, 5 actions out of
//! 50 never repeated; the state's shape is the reconstruction model's
//! prediction from the touch charts of the actions taken; the reward of a
//! step is CD_t − CD_{t+1}, normalised by the initial or the current CD.
//! Reconstructions are the cost: [`ReconEnvironment`] caches the CD of
//! every (object, action set), computes the uncached candidates of a step
//! together (in parallel chunks) and keeps the vision stage of the objects
//! used last.

use std::collections::{HashMap, VecDeque};
use std::path::Path;

use activetouch_recon::data::slot_classes;
use activetouch_recon::data::{Instance, ObjectData, load_object};
use activetouch_recon::graph::MeshGraph;
use activetouch_recon::model::{ImageMaps, ReconModel};
use activetouch_recon::train::{Predictor, ReconConfig, load_run, meshes_of, object_chamfers};
use activetouch_shards::Dataset;
use activetouch_training::burn::tensor::Device;
use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

use crate::policy::{BUDGET, Policy, State};

/// Where CDs come from: the reconstruction model (the environment) or, in
/// tests, a table.
pub trait ChamferSource {
    /// The CD (m²) of the prediction of `object` after `actions` (order
    /// does not matter).
    fn chamfer(&mut self, object: u64, actions: &[usize]) -> Result<f64>;

    /// The CDs of several action sets of one object (the environment
    /// batches them).
    fn chamfers(&mut self, object: u64, sets: &[Vec<usize>]) -> Result<Vec<f64>> {
        sets.iter().map(|s| self.chamfer(object, s)).collect()
    }
}

/// Reward normalisation (the appendix's grid choice).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum RewardNormalisation {
    /// The CD removed, CD_t − CD_{t+1} (m²).
    None,
    /// The CD removed as a fraction of the object's initial CD.
    Initial,
    /// The CD removed as a fraction of the CD before the step.
    Current,
}

/// The reward of a step from CD_t to CD_{t+1}, with CD_0 the initial CD.
pub fn reward(initial: f64, current: f64, next: f64, normalisation: RewardNormalisation) -> f64 {
    let gain = current - next;
    match normalisation {
        RewardNormalisation::None => gain,
        RewardNormalisation::Initial => gain / initial,
        RewardNormalisation::Current => gain / current,
    }
}

/// A played episode: the actions and the CD after 0..=5 of them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Episode {
    /// The object's id.
    pub object: u64,
    /// The actions taken, in order (0..50).
    pub actions: Vec<usize>,
    /// CD (m²) after 0..=5 of them.
    pub chamfer: Vec<f64>,
}

/// The autoencoder latent of the prediction of `object` after `actions`.
pub type LatentFn<'a> = dyn FnMut(u64, &[usize]) -> Result<Vec<f32>> + 'a;

/// Plays `policy` on `object` for the budget of 5 actions; a policy that
/// repeats an action or leaves 0..50 is an error.
pub fn play(
    policy: &mut dyn Policy,
    source: &mut dyn ChamferSource,
    object: u64,
) -> Result<Episode> {
    play_with_latents(policy, source, object, None)
}

/// As [`play`], filling the state's latents (current and initial
/// prediction) with `latent` for the policies that read them.
pub fn play_with_latents(
    policy: &mut dyn Policy,
    source: &mut dyn ChamferSource,
    object: u64,
    mut latent: Option<&mut LatentFn>,
) -> Result<Episode> {
    policy.start(object);
    let mut state = State::new(object);
    if let Some(f) = latent.as_mut() {
        let z = f(object, &[])?;
        state.initial_latent = Some(z.clone());
        state.latent = Some(z);
    }
    let mut chamfer = vec![source.chamfer(object, &[])?];
    for step in 0..BUDGET {
        if step > 0
            && let Some(f) = latent.as_mut()
        {
            state.latent = Some(f(object, &state.actions)?);
        }
        let a = policy.choose(&state);
        if a >= crate::policy::ACTIONS || state.actions.contains(&a) {
            bail!(
                "policy {} chose action {a} after {:?}",
                policy.kind().label(),
                state.actions
            );
        }
        state.actions.push(a);
        chamfer.push(source.chamfer(object, &state.actions)?);
    }
    Ok(Episode {
        object,
        actions: state.actions,
        chamfer,
    })
}

/// Objects whose image maps (V&T, about 6 MB each) the environment keeps.
const IMAGE_MAPS_KEPT: usize = 8;

/// The environment: a trained reconstruction run over a dataset's shards.
pub struct ReconEnvironment {
    pub config: ReconConfig,
    model: ReconModel,
    graph: MeshGraph,
    dataset: Dataset,
    device: Device,
    objects: HashMap<u64, ObjectData>,
    cache: HashMap<(u64, Vec<usize>), f64>,
    /// Each object's prediction with no action, for [`Self::prediction`].
    initial_predictions: HashMap<u64, (Vec<f32>, Vec<i64>)>,
    /// The image maps (V&T) of the objects used last, newest last.
    image_maps: VecDeque<(u64, ImageMaps)>,
    /// Reconstructions computed (cache misses) and answered from the cache.
    pub computed: u64,
    pub cached: u64,
}

impl ReconEnvironment {
    /// The environment of reconstruction run `recon_run` on `dataset`,
    /// its model on `device`.
    pub fn open(dataset: &Path, recon_run: &Path, device: &Device) -> Result<Self> {
        let device = device.clone();
        let (config, model) = load_run(recon_run, &device)?;
        Ok(ReconEnvironment {
            graph: config.graph(),
            model: activetouch_training::burn::module::Module::valid(&model),
            dataset: Dataset::open(dataset)?,
            config,
            device,
            objects: HashMap::new(),
            cache: HashMap::new(),
            initial_predictions: HashMap::new(),
            image_maps: VecDeque::new(),
            computed: 0,
            cached: 0,
        })
    }

    /// The predicted vertices of `instances` of `data` (`Instance::object`
    /// 0), its image maps (V&T) computed once while it is among the
    /// objects used last.
    fn predict(&mut self, data: &ObjectData, instances: &[Instance]) -> Vec<f32> {
        let predictor = Predictor::new(&self.model, &self.graph, self.config.setting, &self.device);
        let maps = if self.config.setting.uses_vision() {
            let at = self.image_maps.iter().position(|(id, _)| *id == data.id);
            let entry = match at {
                Some(i) => self.image_maps.remove(i).expect("a cached entry"),
                None => {
                    let maps = predictor
                        .object_image_maps(data)
                        .expect("a V&T model has image CNNs");
                    (data.id, maps)
                }
            };
            if self.image_maps.len() >= IMAGE_MAPS_KEPT {
                self.image_maps.pop_front();
            }
            self.image_maps.push_back(entry);
            self.image_maps.back().map(|(_, m)| m.clone())
        } else {
            None
        };
        predictor.object_vertices(data, maps.as_ref(), instances)
    }

    /// Object `id`, loaded once (taken out of the map while in use).
    fn take_object(&mut self, id: u64) -> Result<ObjectData> {
        match self.objects.remove(&id) {
            Some(data) => Ok(data),
            None => Ok(load_object(&self.dataset, id, self.config.setting)?),
        }
    }
}

fn key(object: u64, actions: &[usize]) -> (u64, Vec<usize>) {
    let mut a = actions.to_vec();
    a.sort_unstable();
    (object, a)
}

impl ChamferSource for ReconEnvironment {
    fn chamfer(&mut self, object: u64, actions: &[usize]) -> Result<f64> {
        Ok(self.chamfers(object, &[actions.to_vec()])?[0])
    }

    /// Each set's CD is computed from its actions in increasing order
    /// (the cache's key), so a set's CD does not depend on the order it
    /// was first met in: a run resumed with an empty cache computes the
    /// same values as the run it continues.
    fn chamfers(&mut self, object: u64, sets: &[Vec<usize>]) -> Result<Vec<f64>> {
        let mut missing: Vec<Vec<usize>> = sets
            .iter()
            .map(|s| key(object, s).1)
            .filter(|s| !self.cache.contains_key(&(object, s.clone())))
            .collect();
        missing.dedup();
        self.cached += (sets.len() - missing.len()) as u64;
        if !missing.is_empty() {
            let data = self.take_object(object)?;
            let instances: Vec<Instance> = missing
                .iter()
                .map(|s| Instance {
                    object: 0,
                    actions: s.clone(),
                })
                .collect();
            let values = self.predict(&data, &instances);
            let meshes = meshes_of(
                &self.graph,
                std::slice::from_ref(&data),
                &instances,
                &values,
            );
            let cds = object_chamfers(&meshes, &data, &self.config);
            for (set, cd) in missing.iter().zip(cds) {
                self.cache.insert(key(object, set), cd);
                self.computed += 1;
            }
            self.objects.insert(object, data);
        }
        Ok(sets.iter().map(|s| self.cache[&key(object, s)]).collect())
    }
}

impl ReconEnvironment {
    /// The prediction of `object` after `actions`: vertices [V·3] (object
    /// frame) and the slot classes [K] (DDQN_m's state).
    pub fn prediction(&mut self, object: u64, actions: &[usize]) -> Result<(Vec<f32>, Vec<i64>)> {
        // Every DDQN_m episode starts from an object's initial
        // prediction: those are kept (one mesh per object; longer paths
        // are too many to keep at the appendix's 500k episodes).
        if actions.is_empty()
            && let Some(p) = self.initial_predictions.get(&object)
        {
            self.cached += 1;
            return Ok(p.clone());
        }
        let data = self.take_object(object)?;
        let vertices = self.predict(
            &data,
            &[Instance {
                object: 0,
                actions: actions.to_vec(),
            }],
        );
        let classes = slot_classes(&self.graph, &data, actions);
        self.objects.insert(object, data);
        self.computed += 1;
        if actions.is_empty() {
            self.initial_predictions
                .insert(object, (vertices.clone(), classes.clone()));
        }
        Ok((vertices, classes))
    }

    pub fn graph(&self) -> &MeshGraph {
        &self.graph
    }
}

/// A table of CDs by (object, sorted action set): a [`ChamferSource`] for
/// tests and for replaying stored results.
#[derive(Clone, Debug, Default)]
pub struct TableSource {
    pub table: HashMap<(u64, Vec<usize>), f64>,
    /// CD for a set the table does not hold (None: an error).
    pub default: Option<f64>,
}

impl ChamferSource for TableSource {
    fn chamfer(&mut self, object: u64, actions: &[usize]) -> Result<f64> {
        match (self.table.get(&key(object, actions)), self.default) {
            (Some(&v), _) => Ok(v),
            (None, Some(v)) => Ok(v),
            (None, None) => bail!("no CD for object {object} after {actions:?}"),
        }
    }
}
