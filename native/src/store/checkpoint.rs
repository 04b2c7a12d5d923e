//! Trained networks and their optimiser state as burnpack files.

use super::write_atomically;
use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;
use std::path::{Path, PathBuf};

/// Why a checkpoint could not be written or read back.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("cannot write {path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
    #[error("cannot read {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path} is not a usable {what}: {message}")]
    Invalid {
        path: PathBuf,
        what: &'static str,
        message: String,
    },
}

fn invalid(path: &Path, what: &'static str, error: impl std::fmt::Display) -> CheckpointError {
    CheckpointError::Invalid {
        path: path.to_owned(),
        what,
        message: error.to_string(),
    }
}

fn read(path: &Path) -> Result<Bytes, CheckpointError> {
    std::fs::read(path)
        .map(Bytes::from_bytes_vec)
        .map_err(|source| CheckpointError::Read {
            path: path.to_owned(),
            source,
        })
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), CheckpointError> {
    write_atomically(path, bytes).map_err(|source| CheckpointError::Write {
        path: path.to_owned(),
        source,
    })
}

/// Save a network's parameters to `path` (burnpack), replacing any earlier file atomically.
pub fn save_module<M: Module>(module: M, path: &Path) -> Result<(), CheckpointError> {
    let bytes = module
        .into_record()
        .into_bytes()
        .map_err(|e| invalid(path, "network", e))?;
    write(path, &bytes)
}

/// Load parameters from `path` into `module`, which fixes the expected layout: a file from a
/// network of another shape, or a truncated one, is an error naming the file, not a panic.
pub fn load_module<M: Module>(module: M, path: &Path) -> Result<M, CheckpointError> {
    load_module_bytes(module, read(path)?, path)
}

/// [`load_module`] from bytes already read from `path` (which errors name).
pub fn load_module_bytes<M: Module>(module: M, bytes: Bytes, path: &Path) -> Result<M, CheckpointError> {
    let record = ModuleRecord::from_bytes(bytes).map_err(|e| invalid(path, "network checkpoint", e))?;
    module
        .try_load_record(record)
        .map_err(|e| invalid(path, "network checkpoint for this model", e))
}

/// Save an optimiser's state (Adam's moments, step counts) to `path`, atomically.
pub fn save_optimiser(optimiser: &ModuleOptimizer, path: &Path) -> Result<(), CheckpointError> {
    let bytes = optimiser
        .into_bytes()
        .map_err(|e| invalid(path, "optimiser state", e))?;
    write(path, &bytes)
}

/// Load an optimiser's state from `path` into `optimiser` (built with the same settings).
pub fn load_optimiser(optimiser: ModuleOptimizer, path: &Path) -> Result<ModuleOptimizer, CheckpointError> {
    load_optimiser_bytes(optimiser, read(path)?, path)
}

/// [`load_optimiser`] from bytes already read from `path` (which errors name).
pub fn load_optimiser_bytes(
    optimiser: ModuleOptimizer,
    bytes: Bytes,
    path: &Path,
) -> Result<ModuleOptimizer, CheckpointError> {
    optimiser
        .from_bytes(bytes)
        .map_err(|e| invalid(path, "optimiser state", e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::tests::tempdir;
    use burn::optim::GradientsParams;
    use burn::prelude::*;
    use saner_shared::cloud::{PointCloud, PointKind};
    use saner_shared::model::batch::{CloudBatch, SamplingPlan};
    use saner_shared::model::{APointNet, APointNetConfig};
    use saner_shared::rng::Rng;

    fn cloud() -> PointCloud {
        let mut rng = Rng::seed_from_u64(1);
        let mut c = PointCloud::new();
        for _ in 0..150 {
            let p = [
                rng.uniform_f32(-0.2, 0.2),
                rng.uniform_f32(-0.2, 0.2),
                rng.uniform_f32(0.0, 0.1),
            ];
            c.push(p, [200, 40, 40], PointKind::Current).unwrap();
        }
        c
    }

    fn output(model: &APointNet, batch: &CloudBatch) -> Vec<f32> {
        let out = model.forward(batch.positions.clone(), batch.features.clone(), &batch.indices);
        Tensor::cat(vec![out.mean_position, out.mean_embedding], 1)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()
    }

    #[test]
    fn save_then_load_gives_identical_outputs() {
        let device = crate::device::ndarray();
        device.seed(1);
        let dir = tempdir();
        let path = dir.join("a_pointnet.bpk");
        let trained = APointNetConfig::new().init(&device);
        let batch = CloudBatch::new(&[&cloud()], &SamplingPlan::default(), 2, &device).unwrap();
        let expected = output(&trained, &batch);
        save_module(trained, &path).unwrap();
        let fresh = APointNetConfig::new().init(&device);
        assert_ne!(output(&fresh, &batch), expected, "a fresh network differs");
        let loaded = load_module(fresh, &path).unwrap();
        assert_eq!(output(&loaded, &batch), expected);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn wrong_shapes_and_truncated_files_are_clear_errors() {
        let device = crate::device::ndarray();
        let dir = tempdir();
        let path = dir.join("a_pointnet.bpk");
        save_module(APointNetConfig::new().init(&device), &path).unwrap();
        let narrower = APointNetConfig::new().with_sa1(vec![16, 16, 16]).init(&device);
        let err = load_module(narrower, &path).unwrap_err();
        assert!(matches!(err, CheckpointError::Invalid { .. }), "{err}");
        assert!(err.to_string().contains("a_pointnet.bpk"), "{err}");

        let bytes = std::fs::read(&path).unwrap();
        let truncated = dir.join("truncated.bpk");
        std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
        let err = load_module(APointNetConfig::new().init(&device), &truncated).unwrap_err();
        assert!(matches!(err, CheckpointError::Invalid { .. }), "{err}");

        let err = load_module(APointNetConfig::new().init(&device), &dir.join("absent.bpk")).unwrap_err();
        assert!(matches!(err, CheckpointError::Read { .. }), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Resuming must continue the same optimisation: Adam's moments come back with the file,
    /// so the next step from a reloaded optimiser equals the next step of the original.
    #[test]
    fn optimiser_state_round_trips() {
        let device = crate::device::ndarray().autodiff();
        device.seed(3);
        let dir = tempdir();
        let batch = CloudBatch::new(&[&cloud()], &SamplingPlan::default(), 2, &device).unwrap();
        let step = |model: APointNet, optimiser: &mut ModuleOptimizer| {
            let out = model.forward(batch.positions.clone(), batch.features.clone(), &batch.indices);
            let loss = (out.mean_position.clone() * out.mean_position).sum();
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            optimiser.step(1e-3, model, grads)
        };
        let mut optimiser = saner_shared::model::adam().init();
        let model = step(APointNetConfig::new().init(&device), &mut optimiser);
        save_module(model.clone(), &dir.join("m.bpk")).unwrap();
        save_optimiser(&optimiser, &dir.join("o.bpk")).unwrap();

        let continued = step(model, &mut optimiser);
        let mut reloaded_optimiser =
            load_optimiser(saner_shared::model::adam().init(), &dir.join("o.bpk")).unwrap();
        let reloaded = load_module(APointNetConfig::new().init(&device), &dir.join("m.bpk")).unwrap();
        let resumed = step(reloaded, &mut reloaded_optimiser);
        let fresh_adam = step(
            load_module(APointNetConfig::new().init(&device), &dir.join("m.bpk")).unwrap(),
            &mut saner_shared::model::adam().init(),
        );
        let plain = crate::device::ndarray();
        let eval_batch = CloudBatch::new(&[&cloud()], &SamplingPlan::default(), 2, &plain).unwrap();
        let a = output(&continued.valid(), &eval_batch);
        let b = output(&resumed.valid(), &eval_batch);
        let c = output(&fresh_adam.valid(), &eval_batch);
        assert_eq!(a, b, "a resumed run takes the same step");
        assert_ne!(a, c, "without the saved moments the step differs");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
