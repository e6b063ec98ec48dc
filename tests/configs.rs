//! Every shipped config parses strictly and names a registered model; the paper preset says
//! what the paper says.
use pdcast::config::Config;
use std::path::Path;

#[test]
fn shipped_configs_parse() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/configs");
    let mut n = 0;
    let bench = format!("{dir}/bench");
    let files = std::fs::read_dir(dir)
        .unwrap()
        .chain(std::fs::read_dir(&bench).unwrap());
    for e in files {
        let p = e.unwrap().path();
        if p.extension().and_then(|x| x.to_str()) != Some("yaml") {
            continue;
        }
        let c = Config::load(&p, &[]).unwrap_or_else(|e| panic!("{}: {e:#}", p.display()));
        assert!(
            pdcast::model::config::MODELS.contains(&c.model.name.as_str()),
            "{}",
            p.display()
        );
        n += 1;
    }
    assert!(n >= 12);
    // the benchmark's models share one budget: data (but the training horizons), optimiser,
    // schedule, loss, steps; each trains on Δ 0 and 1 at least, all within the scored {0, 1, 3, 5}
    let load = |m: &str| {
        let mut c = Config::load(Path::new(&format!("{bench}/{m}.yaml")), &[]).unwrap();
        let h = std::mem::take(&mut c.data.horizons);
        assert!(h.starts_with(&[0, 1]), "{m}: {h:?}");
        assert!(h.iter().all(|d| [0, 1, 3, 5].contains(d)), "{m}: {h:?}");
        c
    };
    let p = load("pdcast");
    for m in ["codeps_plus", "depth_ps_plus", "oracle"] {
        let c = load(m);
        assert_eq!(c.model.name, m);
        assert_eq!(
            (
                &c.data,
                &c.optim,
                &c.schedule,
                &c.loss,
                c.train.steps,
                c.seed
            ),
            (
                &p.data,
                &p.optim,
                &p.schedule,
                &p.loss,
                p.train.steps,
                p.seed
            ),
            "{m}"
        );
        assert_eq!(c.model.decoder_channels, p.model.decoder_channels, "{m}");
    }
    // every benchmark model loads stage 0's files through the very `model.init` blocks of its
    // paper config (tools/benchmark.py runs it where `checkpoints/pretrained/` holds them)
    for m in ["pdcast", "codeps_plus", "depth_ps_plus", "oracle"] {
        let paper = Config::load(Path::new(&format!("{dir}/{m}_kitti360.yaml")), &[]).unwrap();
        assert_eq!(load(m).model.init, paper.model.init, "{m}");
    }
    let paper = Config::load(
        std::path::Path::new(&format!("{dir}/pdcast_kitti360.yaml")),
        &[],
    )
    .unwrap();
    assert_eq!(paper.data.resize, [192, 704]);
    assert_eq!(paper.data.past_frames, 4);
    assert_eq!(paper.data.horizons, vec![0, 1, 3, 5]);
    assert_eq!(paper.optim.kind, pdcast::train::optim::OptimKind::Adam);
    assert_eq!(paper.optim.lr, 1e-4);
    assert_eq!(paper.model.encoder, pdcast::model::swin::SwinConfig::tiny());
    assert_eq!(paper.loss.weights.center, 10.0);
    assert_eq!(paper.loss.weights.offset, 0.1);
    // the paper's initialisation: Swin-T encoder, CoDEPS decoders; the CoDEPS entry is the one
    // tests/convert_codeps.rs (`pdcast_decoders_from_codeps_through_model_init`) loads
    let init = &paper.model.init;
    assert_eq!(init.len(), 3);
    assert_eq!(
        (init[0].prefix.as_str(), init[1].prefix.as_str()),
        ("encoder.", "")
    );
    assert!(init[1].file.ends_with("codeps_decoders.safetensors"));
    assert_eq!(
        init[1].allow_missing,
        ["encoder.", "temporal.", "forecast.", "adapter.", "pose."]
    );
    // CoDEPS's PoseNet, fed the ImageNet-normalised pairs it was trained on
    assert!(init[2].file.ends_with("codeps_pose.safetensors"));
    assert_eq!(
        paper.model.pose_input,
        pdcast::model::pose::PoseInput::Imagenet
    );
}

/// `loss.preset` fills the keys a config leaves unset; keys set in the config (or by `--set`)
/// win, and a resolved config loads back to itself.
#[test]
fn loss_presets_fill_unset_keys() {
    use pdcast::loss::{InstanceReduction, PhotometricImages};
    let c = Config::from_yaml("loss:\n  preset: codeps\n", &[]).unwrap();
    let w = &c.loss.weights;
    assert_eq!(
        (w.photo, w.smooth, w.sem, w.center, w.offset),
        (10.0, 1e-3, 1.0, 20.0, 0.1)
    );
    assert_eq!(c.loss.instance_reduction, InstanceReduction::Mean);
    assert_eq!(c.loss.photometric_images, PhotometricImages::Augmented);
    let p = Config::from_yaml("", &["loss.preset=panoptic_deeplab".into()]).unwrap();
    assert_eq!(
        (p.loss.weights.center, p.loss.weights.offset),
        (200.0, 0.01)
    );
    assert_eq!(p.loss.instance_reduction, InstanceReduction::Weighted);
    let o = Config::from_yaml(
        "loss:\n  preset: codeps\n  weights:\n    center: 5\n",
        &["loss.instance_reduction=weighted".into()],
    )
    .unwrap();
    assert_eq!((o.loss.weights.center, o.loss.weights.photo), (5.0, 10.0));
    assert_eq!(o.loss.instance_reduction, InstanceReduction::Weighted);
    // the default preset is the paper's, equal to the field defaults
    let d = Config::from_yaml("", &[]).unwrap();
    assert_eq!(
        d.loss,
        Config::from_yaml("loss:\n  preset: paper\n", &[])
            .unwrap()
            .loss
    );
    assert_eq!(Config::from_yaml(&o.to_yaml(), &[]).unwrap(), o);
    let e = Config::from_yaml("loss:\n  preset: monodepth\n", &[]).unwrap_err();
    assert!(format!("{e:#}").contains("loss.preset"), "{e:#}");
}
