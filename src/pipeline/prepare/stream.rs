//! The set-up of a stream (`cmws stream`): as an archive's, but with no co-add to solve the
//! geometry on. The pipeline must give it (`register.geometry`, or `register.geometry_from`
//! an earlier run's); a geometry without an offset is placed on the first frame's zeroth
//! order, which also stands for the co-add the register stage correlates against.

use super::{
    assemble, check_frame_dims, detrend_of, given_geometry, read_images, response_of, sensor_of,
    Known, Prepared,
};
use crate::io::pixels::Pixel;
use crate::pipeline::config::{PipelineConfig, RegisterParams, StackParams};
use crate::pipeline::PipelineError;
use crate::reduce::reduction::GeometrySource;
use crate::reduce::stage::{FrameRecord, Stage};
use std::path::Path;

/// Prepares the stages for frames like `first` arriving from `source` (a name for
/// messages); `first` goes through detrend here (the caller reduces a fresh copy).
pub fn prepare_stream(
    cfg: &PipelineConfig,
    first: &mut FrameRecord,
    source: &str,
) -> Result<Prepared, PipelineError> {
    let register = cfg.params::<RegisterParams>();
    let given = register
        .and_then(|r| r.geometry)
        .ok_or_else(|| PipelineError::Invalid {
            file: cfg.file.clone(),
            key: "register.geometry".into(),
            value: "absent".into(),
            reason: "a stream has no co-add to solve the geometry on: give register.geometry or \
                 register.geometry_from"
                .into(),
        })?;
    let sensor = sensor_of(cfg)?;
    let images = read_images(cfg)?;
    check_frame_dims(cfg, &images, first.image.dim())?;
    let detrend = detrend_of(cfg, &images)?;
    let input = |message: String| PipelineError::Input {
        path: source.into(),
        message,
    };
    if let Err(why) = detrend.run(first) {
        return Err(input(format!(
            "its first frame cannot place the geometry: {}",
            why.0
        )));
    }
    if let Some(why) = &first.rejection {
        return Err(input(format!(
            "its first frame cannot place the geometry: {why}"
        )));
    }
    let bg = first.background;
    let image = crate::with_pixels!(&first.image, px => px.mapv(|v| v.adu() - bg));
    let geometry = given_geometry(&sensor, &given, &image);
    let geometry_source = match register.and_then(|r| r.geometry_from.clone()) {
        Some(from) => GeometrySource::ScaleAndRotationFrom(from),
        None => GeometrySource::Given,
    };
    assemble(
        cfg,
        Known {
            response: response_of(cfg, &sensor)?,
            sensor,
            images,
            stack_by: cfg.params::<StackParams>().map(StackParams::by),
            geometry,
            geometry_source,
            nominal_scale_px_per_lod: given.scale_px_per_lod,
            stacked: image,
            stacked_frames: 1,
        },
        Path::new(source),
        Vec::new(),
        0.0,
    )
}
