//! Dataset recipes: `name`, `seed`, and a table per stage. Every field has the
//! paper's value as its default; `datasets/quickstart.toml` is the small preset.

use std::path::{Path, PathBuf};

use activetouch_config::protocol::Split;
use activetouch_objects::ObjectsConfig;
use activetouch_simulation::grasp::GraspSettings;
use activetouch_simulation::hand::HandConfig;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// A dataset recipe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Recipe {
    /// Short name, used for the default output folder.
    pub name: String,
    /// The root of every random choice in the dataset.
    pub seed: u64,
    /// The objects stage.
    #[serde(default)]
    pub objects: ObjectsConfig,
    /// The hand (URDF, sensor frames, open pose).
    #[serde(default)]
    pub hand: HandConfig,
    /// The grasp simulation.
    #[serde(default)]
    pub grasps: GraspSettings,
    /// How objects are grouped into shard files.
    #[serde(default)]
    pub shards: ShardSettings,
    /// Split sizes (objects per split); without the table, the paper's
    /// proportions of the objects there are.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub splits: Option<SplitSizes>,
}

impl Recipe {
    /// The split sizes for `objects` objects: the `[splits]` table, or the
    /// paper's proportions (7700 : 7700 : 7700 : 2000 : 1000) rounded by
    /// largest remainders.
    pub fn split_sizes(&self, objects: u64) -> SplitSizes {
        if let Some(s) = &self.splits {
            return s.clone();
        }
        let paper = SplitSizes::default();
        let total = paper.total();
        let exact: Vec<(f64, u64)> = paper
            .named()
            .iter()
            .map(|(_, n)| {
                let share = *n as f64 * objects as f64 / total as f64;
                (share, share.floor() as u64)
            })
            .collect();
        let mut sizes: Vec<u64> = exact.iter().map(|e| e.1).collect();
        let mut order: Vec<usize> = (0..5).collect();
        order.sort_by(|&a, &b| {
            let (ra, rb) = (
                exact[a].0 - exact[a].1 as f64,
                exact[b].0 - exact[b].1 as f64,
            );
            rb.total_cmp(&ra).then(a.cmp(&b))
        });
        let missing = objects - sizes.iter().sum::<u64>();
        for &k in order.iter().take(missing as usize) {
            sizes[k] += 1;
        }
        SplitSizes {
            reconstruction_train: sizes[0],
            autoencoder_train: sizes[1],
            policy_train: sizes[2],
            validation: sizes[3],
            test: sizes[4],
        }
    }
}

impl activetouch_config::Validate for Recipe {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        c.rule("name", "must be a non-empty folder name");
        c.rule(
            "splits",
            "must add up to [objects] count (procedural objects; a folder's are checked against its files)",
        );
        if self.name.trim().is_empty() || self.name.contains(['/', '\\']) {
            c.fail(
                "name",
                format!("{:?}", self.name),
                "must be a non-empty folder name",
            );
        }
        // seed: any.
        c.table("objects", &self.objects);
        c.table("hand", &self.hand);
        c.table("grasps", &self.grasps);
        c.table("shards", &self.shards);
        if let Some(splits) = &self.splits {
            c.table("splits", splits);
            // Folder sources are checked against the files found, when
            // generating.
            if let Some(total) = splits.checked_total()
                && self.objects.source == activetouch_objects::SourceKind::Procedural
                && total != self.objects.count as u64
            {
                c.fail(
                    "splits",
                    format!("{total} objects in all"),
                    &format!(
                        "[splits] must add up to [objects] count = {}",
                        self.objects.count
                    ),
                );
            }
        }
    }
}

impl activetouch_config::Validate for ShardSettings {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        c.between(
            "objects_per_shard",
            self.objects_per_shard,
            1,
            activetouch_config::limits::MAX_OBJECTS,
        );
        // Readers refuse chunks over 256 MiB uncompressed (a damaged size
        // field must not allocate exabytes): a chunk closes after this many
        // bytes plus one message.
        c.between("chunk_bytes", self.chunk_bytes, 1, 64 << 20);
    }
}

/// How objects are grouped into shards.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ShardSettings {
    /// Consecutive objects per shard file (every stage uses the same ranges).
    pub objects_per_shard: u64,
    /// Target chunk size before compression (bytes): a chunk closes once
    /// it holds more. 1 (the default) puts every message in its own zstd
    /// chunk, so a random read decompresses exactly the message it wants
    /// (measured: 10k random touches/s on one core vs 1.9k with 128 KiB
    /// chunks, for 1% more bytes).
    pub chunk_bytes: u64,
}

impl Default for ShardSettings {
    fn default() -> Self {
        Self {
            objects_per_shard: 100,
            chunk_bytes: 1,
        }
    }
}

/// Objects per split, as the release: the splits are drawn by shuffling
/// the object ids with the recipe's seed and cutting in this order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SplitSizes {
    /// Objects of the reconstruction models' training split (the paper: 7,700).
    pub reconstruction_train: u64,
    /// Objects of the autoencoder's training split (the paper: 7,700).
    pub autoencoder_train: u64,
    /// Objects of the policies' training split (the paper: 7,700).
    pub policy_train: u64,
    /// Objects of the validation split (the paper: 2,000).
    pub validation: u64,
    /// Objects of the test split (the paper: 1,000).
    pub test: u64,
}

impl Default for SplitSizes {
    fn default() -> Self {
        Self {
            reconstruction_train: 7_700,
            autoencoder_train: 7_700,
            policy_train: 7_700,
            validation: 2_000,
            test: 1_000,
        }
    }
}

impl SplitSizes {
    /// (name, size) in cutting order.
    pub fn named(&self) -> [(&'static str, u64); 5] {
        let size = |split| match split {
            Split::ReconstructionTrain => self.reconstruction_train,
            Split::AutoencoderTrain => self.autoencoder_train,
            Split::PolicyTrain => self.policy_train,
            Split::Validation => self.validation,
            Split::Test => self.test,
        };
        Split::ALL.map(|split| (split.name(), size(split)))
    }

    /// The objects of all five splits (each at most
    /// [`MAX_OBJECTS`](activetouch_config::limits::MAX_OBJECTS), as a
    /// checked recipe's are, so the sum cannot overflow).
    pub fn total(&self) -> u64 {
        self.checked_total()
            .expect("split sizes are checked at load: each at most MAX_OBJECTS")
    }

    /// The objects of all five splits, or `None` if the sum overflows.
    pub fn checked_total(&self) -> Option<u64> {
        self.named()
            .iter()
            .try_fold(0u64, |sum, (_, n)| sum.checked_add(*n))
    }
}

impl activetouch_config::Validate for SplitSizes {
    fn validate(&self, c: &mut activetouch_config::Checks) {
        for (name, size) in self.named() {
            c.between(name, size, 0, activetouch_config::limits::MAX_OBJECTS);
        }
    }
}

/// A recipe with the file it came from.
#[derive(Debug, Clone)]
pub struct LoadedRecipe {
    pub recipe: Recipe,
    pub path: PathBuf,
    /// SHA-256 (hex) of the recipe as parsed (all defaults filled in, TOML
    /// re-serialised), so formatting and comments do not change it.
    pub hash: String,
}

impl LoadedRecipe {
    /// The folder holding the recipe (relative paths inside are resolved
    /// against it).
    pub fn dir(&self) -> &Path {
        self.path.parent().unwrap_or(Path::new("."))
    }
}

/// A recipe that cannot be used, with the file named.
#[derive(Debug, thiserror::Error)]
pub enum RecipeError {
    #[error("cannot read recipe {path}: {error}")]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("recipe {path} is not valid: {message}")]
    Invalid { path: PathBuf, message: String },
}

impl Recipe {
    /// Parses a recipe from TOML text; `path` only names it in errors. The
    /// shipped hand's open poses, when the recipe leaves them out, are
    /// filled in like every other default, so the recipe's hash covers
    /// them.
    pub fn parse(text: &str, path: &Path) -> Result<Recipe, RecipeError> {
        let mut recipe: Recipe = toml::from_str(text).map_err(|e| RecipeError::Invalid {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        recipe.hand = recipe.hand.with_defaults_spelled_out();
        Ok(recipe)
    }

    /// The canonical TOML form (defaults filled in).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a recipe always serialises")
    }

    /// SHA-256 (hex) of the canonical form.
    pub fn hash(&self) -> String {
        let digest = Sha256::digest(self.to_toml().as_bytes());
        digest.iter().map(|b| format!("{b:02x}")).collect()
    }
}

/// Reads and checks a recipe file.
pub fn load_recipe(path: &Path) -> Result<LoadedRecipe, RecipeError> {
    let text = std::fs::read_to_string(path).map_err(|error| RecipeError::Read {
        path: path.to_path_buf(),
        error,
    })?;
    let recipe = Recipe::parse(&text, path)?;
    activetouch_config::check(&recipe, path).map_err(|e| RecipeError::Invalid {
        path: path.to_path_buf(),
        message: match e {
            activetouch_config::ConfigError::Fields { problems, .. } => problems.join("; "),
            other => other.to_string(),
        },
    })?;
    let hash = recipe.hash();
    Ok(LoadedRecipe {
        recipe,
        path: path.to_path_buf(),
        hash,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_and_unknown_fields_are_refused() {
        let r = Recipe::parse("name = \"x\"\nseed = 1\n", Path::new("x.toml")).unwrap();
        assert_eq!(r.objects.count, 26_100);
        assert_eq!(r.objects.vertex_budget, 500);
        assert_eq!(r.objects.ground_truth_points, 30_000);
        let e = Recipe::parse(
            "name = \"x\"\nseed = 1\n[objects]\ncont = 3\n",
            Path::new("bad.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("bad.toml") && e.contains("cont"), "{e}");
    }

    #[test]
    fn splits_default_to_the_papers_proportions() {
        let r = Recipe::parse("name = \"x\"\nseed = 1\n", Path::new("x.toml")).unwrap();
        assert_eq!(r.split_sizes(26_100), SplitSizes::default());
        for n in [1u64, 3, 40, 199, 1000] {
            assert_eq!(r.split_sizes(n).total(), n);
        }
        let s = r.split_sizes(40);
        assert_eq!((s.reconstruction_train, s.validation, s.test), (12, 3, 1));
        let e =
            load_recipe_text("name = \"x\"\nseed = 1\n[objects]\ncount = 5\n[splits]\ntest = 4\n");
        assert!(e.contains("[splits] must add up to"), "{e}");
    }

    fn load_recipe_text(text: &str) -> String {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.toml");
        std::fs::write(&path, text).unwrap();
        load_recipe(&path).unwrap_err().to_string()
    }

    /// Every numeric field of a recipe has a refusal case naming the file,
    /// the field and its range (and a field added without one fails here).
    #[test]
    fn every_recipe_field_is_checked_at_load() {
        // TABLE | LINE | what the error says, one case a line.
        let cases = include_str!("recipe_bad_fields.txt")
            .lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| {
                let parts: Vec<&str> = l.split(" | ").collect();
                assert_eq!(parts.len(), 3, "recipe_bad_fields.txt: {l}");
                (parts[0], parts[1], parts[2])
            })
            .collect::<Vec<_>>();
        for &(table, line, expected) in &cases {
            let e = load_recipe_text(&format!("name = \"x\"\nseed = 1\n[{table}]\n{line}\n"));
            assert!(e.contains("r.toml") && e.contains(expected), "{line}: {e}");
        }
        // Fields that take any value.
        let any = ["seed"];
        let recipe = Recipe::parse("name = \"x\"\nseed = 1\n", Path::new("x")).unwrap();
        let value = toml::Value::try_from(&recipe).unwrap();
        let mut fields = Vec::new();
        for (table, v) in value.as_table().unwrap() {
            match v.as_table() {
                Some(t) => fields.extend(t.keys().map(|k| format!("{table}.{k}"))),
                None => fields.push(table.clone()),
            }
        }
        for field in fields {
            let short = field.rsplit('.').next().unwrap();
            let numeric_or_list =
                !["source", "name", "urdf", "require_closed", "closing"].contains(&short);
            assert!(
                !numeric_or_list
                    || any.contains(&field.as_str())
                    || cases
                        .iter()
                        .any(|(t, l, _)| field == format!("{t}.{}", l.split(' ').next().unwrap())),
                "no refusal case for {field}"
            );
        }
        let e = load_recipe_text("name = \"\"\nseed = 1\n");
        assert!(
            e.contains("name = \"\": must be a non-empty folder name"),
            "{e}"
        );
    }

    /// `datasets/paper.toml` spells out every field of every table, each
    /// with its default value.
    #[test]
    fn the_paper_recipe_spells_out_every_default() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../datasets/paper.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let paper = load_recipe(&path).unwrap().recipe;
        let defaults = Recipe::parse("name = \"paper\"\nseed = 2021\n", &path).unwrap();
        let (p, d) = (
            toml::Value::try_from(&paper).unwrap(),
            toml::Value::try_from(&defaults).unwrap(),
        );
        let written: toml::Table = text.parse().unwrap();
        for table in ["objects", "hand", "grasps", "shards"] {
            assert_eq!(p[table], d[table], "[{table}] differs from the defaults");
            for key in d[table].as_table().unwrap().keys() {
                assert!(
                    written[table].get(key).is_some(),
                    "[{table}] {key} is not spelled out in paper.toml"
                );
            }
        }
        assert_eq!(paper.splits, Some(SplitSizes::default()));
    }

    #[test]
    fn the_hash_ignores_formatting_but_not_values() {
        let a = Recipe::parse("name = \"x\"\nseed = 1\n", Path::new("a")).unwrap();
        let b = Recipe::parse(
            "# comment\nseed = 1\nname = 'x'\n[objects]\n",
            Path::new("b"),
        )
        .unwrap();
        let c = Recipe::parse("name = \"x\"\nseed = 2\n", Path::new("c")).unwrap();
        assert_eq!(a.hash(), b.hash());
        assert_ne!(a.hash(), c.hash());
    }
}
