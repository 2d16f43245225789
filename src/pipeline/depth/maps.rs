//! Depth that needs no compute: the input's sensor maps and a folder of
//! maps, each checked against the frames' size once.

use std::path::{Path, PathBuf};

use super::PipelineError;
use super::{check_size, err, finish, DepthInputs, DepthSource, DepthStageOutput, MapFile, Maps};
use crate::geometry::depth::DepthUnit;
use crate::geometry::DepthMap;
use crate::gpu::GpuContext;

/// The input's depth sensor (a TUM RGB-D folder's `depth.txt`).
pub struct SensorDepth;

/// A folder of maps named by the frames' stems.
pub struct FolderDepth {
    /// The folder.
    pub dir: PathBuf,
    /// The maps are relative disparity, not metres.
    pub relative: bool,
}

impl DepthSource for SensorDepth {
    fn name(&self) -> String {
        "the sensor's".into()
    }

    fn is_sensor(&self) -> bool {
        true
    }

    fn maps(
        &self,
        _: &GpuContext,
        from: &DepthInputs,
        _: &Path,
        _: &mut dyn FnMut(&str),
    ) -> Result<DepthStageOutput, PipelineError> {
        let input = from.input;
        let check = |m: &DepthMap, p: &Path| check_size(m, p, input);
        if !input.has_sensor_depth() {
            return Err(err(format!(
                "--depth sensor: {} ({}) has no depth maps (a TUM RGB-D folder's depth.txt); \
             give --depth model --depth-weights <Depth-Anything checkpoint>, \
             --depth <folder of .npy maps>, or --depth triangulate",
                input.root.display(),
                input.kind.name()
            )));
        }
        let mut files = Vec::with_capacity(input.len());
        for i in 0..input.len() {
            let path = input.sensor_depth_file(i).ok_or_else(|| {
                err(format!(
                    "frame {i} ({}) has no associated depth map in depth.txt",
                    input.stems[i]
                ))
            })?;
            let file = MapFile::Png(path.to_path_buf(), DepthUnit::Metres);
            check(&file.read()?, file.path())?;
            files.push(file);
        }
        Ok(DepthStageOutput {
            maps: Maps::Dense(files),
            relative: false,
            max_depth: 10.0,
            reused: true,
            report: None,
            camera: None,
        })
    }
}

impl DepthSource for FolderDepth {
    fn name(&self) -> String {
        format!(
            "{} maps from {}",
            if self.relative { "relative" } else { "metric" },
            self.dir.display()
        )
    }

    fn maps(
        &self,
        _: &GpuContext,
        from: &DepthInputs,
        _: &Path,
        _: &mut dyn FnMut(&str),
    ) -> Result<DepthStageOutput, PipelineError> {
        let (input, folder, relative) = (from.input, &self.dir, &self.relative);
        let check = |m: &DepthMap, p: &Path| check_size(m, p, input);
        let unit = if *relative {
            DepthUnit::Relative
        } else {
            DepthUnit::Metres
        };
        let mut files = Vec::with_capacity(input.len());
        for stem in &input.stems {
            let npy = folder.join(format!("{stem}.npy"));
            let png = folder.join(format!("{stem}.png"));
            let file = if npy.is_file() {
                MapFile::Npy(npy, unit)
            } else if png.is_file() {
                MapFile::Png(png, unit)
            } else {
                return Err(err(format!(
                    "no depth map for frame {stem} in {}: expected {stem}.npy (as \
                 `splatting-tapir depth` writes) or {stem}.png (16-bit, TUM's 5000 per metre)",
                    folder.display()
                )));
            };
            check(&file.read()?, file.path())?;
            files.push(file);
        }
        Ok(finish(files, *relative, 20.0, true))
    }
}
