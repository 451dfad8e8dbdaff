//! The registry and the typed parameters: every kind parses its defaults, the order is the
//! one pipelines run in, and errors name the key and the value as written.

use super::*;
use crate::reduce::stage::Origin;

fn table(text: &str) -> toml::Table {
    toml::from_str(text).unwrap()
}

#[test]
fn every_kind_parses_an_empty_table_but_stack_which_needs_a_key() {
    for k in REGISTRY {
        let r = (k.parse)(toml::Table::new());
        assert_eq!(r.is_ok(), k.name != "stack", "{}: {r:?}", k.name);
    }
    assert_eq!(rank("detrend"), Some(0));
    assert!(rank("register") < rank("photometry") && rank("strehl") < rank("stack"));
    assert!(kind("nope").is_none());
}

#[test]
fn errors_name_the_key_and_the_value_as_written() {
    let e = (kind("register").unwrap().parse)(table("method = \"guess\"")).unwrap_err();
    assert_eq!((e.key.as_str(), e.value.as_str()), ("method", "\"guess\""));
    let e = (kind("register").unwrap().parse)(table("geometry = { scale_px_per_lod = -4.0 }"))
        .unwrap_err();
    assert_eq!(e.key, "geometry.scale_px_per_lod");
    let e = (kind("focus-fit").unwrap().parse)(table("seeing = \"windy\"")).unwrap_err();
    assert!(e.key == "seeing" && e.reason.contains("measured"), "{e:?}");
    let e = (kind("detrend").unwrap().parse)(table("offset = \"bias\"")).unwrap_err();
    assert!(e.key == "offset" && e.reason.contains("border"), "{e:?}");
    // the masks' and the centroid window's steps: 0 (exact) up to half a pixel
    for (k, key) in [
        ("photometry", "mask_step_px"),
        ("register", "window_step_px"),
    ] {
        assert!((kind(k).unwrap().parse)(table(&format!("{key} = 0.0"))).is_ok());
        let e = (kind(k).unwrap().parse)(table(&format!("{key} = 0.7"))).unwrap_err();
        assert!(e.key == key && e.value == "0.7", "{e:?}");
    }
    // a misspelt key is the stage's error, not a key's
    let e = (kind("strehl").unwrap().parse)(table("radius = 1.0")).unwrap_err();
    assert!(e.key.is_empty() && e.reason.contains("radius"), "{e:?}");
}

#[test]
fn seeing_is_a_word_or_a_residual_in_radians() {
    let read = |v: &str| {
        let p = (kind("spectral").unwrap().parse)(table(&format!("seeing = {v}"))).unwrap();
        (*p).as_any()
            .downcast_ref::<spectral::SpectralParams>()
            .unwrap()
            .seeing
    };
    assert_eq!(read("\"measured\""), Seeing::Measured);
    assert_eq!(read("\"none\""), Seeing::None);
    assert_eq!(read("0.3"), Seeing::Rms(0.3));
    assert_eq!(read("\"0.25\""), Seeing::Rms(0.25));
}

#[test]
fn a_frame_keeps_results_and_sheds_working_values_with_its_image() {
    let origin = Origin {
        file: "a.fits".into(),
        frame: 0,
        time_s: 0.0,
        group: None,
    };
    let mut f = FrameRecord::new(origin, Array2::<f64>::zeros((4, 4)));
    f.put(detrend::Flux(2.0));
    f.put(detrend::Flux(3.0));
    f.put_scratch(detrend::Saturated(vec![(1, 1)]));
    assert_eq!(f.get::<detrend::Flux>(), Some(&detrend::Flux(3.0)));
    assert!(f.get::<detrend::Saturated>().is_some());
    f.shed();
    assert!(f.get::<detrend::Saturated>().is_none() && f.image.is_empty());
    assert_eq!(f.get::<detrend::Flux>(), Some(&detrend::Flux(3.0)));
    // a kind's columns are NaN where its stage left nothing
    let rows = vec![f];
    let cols = (strehl::KIND.columns)(&rows, &[]);
    assert_eq!(cols[0].0, "strehl");
    assert!(cols[0].1[0].is_nan());
    assert_eq!((detrend::KIND.columns)(&rows, &[])[0].1, vec![3.0]);
}

#[test]
fn a_saturated_pixel_anywhere_flags_the_frame_unless_it_is_masked_as_bad() {
    use detrend::{BadPixels, Detrend, Offset};
    use std::sync::Arc;
    let origin = Origin {
        file: "a.fits".into(),
        frame: 0,
        time_s: 0.0,
        group: None,
    };
    let mut image = ndarray::Array2::from_elem((16, 16), 10.0);
    // a 12-bit camera cannot read 60000: a corrupt or saturated pixel far from the star
    image[[2, 13]] = 60000.0;
    let mut stage = Detrend {
        label: "detrend".into(),
        offset: Offset::Fixed(0.0),
        dark: None,
        bad_pixels: None,
        saturation_adu: 4095.0,
        halo_per_flux: 0.0,
    };
    let mut f = FrameRecord::new(origin.clone(), image.clone());
    stage.run(&mut f).unwrap();
    let why = f.rejection.clone().expect("flagged");
    assert!(
        why.contains("1 pixels at or above saturation_adu 4095") && why.contains("x 13, y 2"),
        "{why}"
    );
    let mut mask = ndarray::Array2::zeros((16, 16));
    mask[[2, 13]] = 1.0;
    stage.bad_pixels = Some(Arc::new(BadPixels::from_map(&mask)));
    let mut g = FrameRecord::new(origin, image);
    stage.run(&mut g).unwrap();
    assert!(g.rejection.is_none(), "{:?}", g.rejection);
    assert!(g.get::<detrend::Saturated>().unwrap().0.is_empty());
    // repaired from its neighbours: the flux is the 255 good pixels' and the repaired one's
    assert_eq!(g.get::<detrend::Flux>().unwrap().0, 2560.0);
}
