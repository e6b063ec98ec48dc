//! Our Adam/AdamW against torch.optim (tools/reference/optim.py) over a fixed gradient sequence.
mod common;
use pdcast::train::optim::{OptimConfig, OptimKind, Optimizer, ParamGroupConfig};
use std::collections::HashMap;
use tch::{nn, Device, Kind, Tensor};

/// `group`: a second parameter `head.b` in a group with (lr_mult, weight_decay).
fn check(kind: OptimKind, wd: f64, group: Option<(f64, f64)>) {
    let dir = common::tmpdir(&format!("optim-{kind:?}-{wd}-{}", group.is_some()));
    let steps = 25;
    tch::manual_seed(3);
    let w0 = Tensor::randn([4, 5], (Kind::Float, Device::Cpu));
    let g = Tensor::randn([steps, 4, 5], (Kind::Float, Device::Cpu)) * 3.0;
    let b0 = Tensor::randn([4, 5], (Kind::Float, Device::Cpu));
    let input = dir.join("in.safetensors");
    pdcast::tensor_io::write(
        &input,
        &[
            ("w".into(), w0.shallow_clone()),
            ("g".into(), g.shallow_clone()),
            ("b".into(), b0.shallow_clone()),
        ],
        HashMap::new(),
    )
    .unwrap();
    let out = dir.join("out.safetensors");
    let name = if kind == OptimKind::Adam {
        "adam"
    } else {
        "adamw"
    };
    let (lr, wds) = (0.01, wd.to_string());
    let mut args = vec![
        input.to_str().unwrap().to_string(),
        out.to_str().unwrap().to_string(),
        name.to_string(),
        "0.01".to_string(),
        wds,
        steps.to_string(),
    ];
    if let Some((m, gwd)) = group {
        args.extend([m.to_string(), gwd.to_string()]);
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    common::run_py("tools/reference/optim.py", &args);

    let vs = nn::VarStore::new(Device::Cpu);
    let w = vs.root().var_copy("w", &w0);
    let b = group.map(|_| (vs.root() / "head").var_copy("b", &b0));
    let cfg = OptimConfig {
        kind,
        lr,
        weight_decay: wd,
        groups: group
            .map(|(lr_mult, gwd)| ParamGroupConfig {
                prefix: "head.".into(),
                lr_mult,
                weight_decay: Some(gwd),
            })
            .into_iter()
            .collect(),
        ..Default::default()
    };
    let mut opt = Optimizer::new(&vs, &cfg).unwrap();
    let term =
        |p: &Tensor, k: i64| (p * g.get(k)).sum(Kind::Float) + (p * p).sum(Kind::Float) * 0.5;
    for k in 0..steps {
        opt.zero_grad().unwrap();
        let mut loss = term(&w, k);
        if let Some(b) = &b {
            loss += term(b, k);
        }
        loss.backward();
        opt.step(lr);
    }
    let want = pdcast::tensor_io::read(&out).unwrap().tensors;
    let diff = (&w.detach() - &want["w"]).abs().max().double_value(&[]);
    // 1e-6 absolute on weights of magnitude ~1 after a few steps: ~8 ulp per step of
    // elementwise updates, which no thread count or vector width reorders (no reductions);
    // `make test-isa` records the capped run beside it
    common::measured(
        &format!("parity_optim/{kind:?} wd={wd} w"),
        diff,
        f64::NAN,
        1e-6,
    );
    assert!(diff < 1e-6, "{kind:?} wd={wd}: max |diff| {diff}");
    if let Some(b) = &b {
        let diff = (&b.detach() - &want["b"]).abs().max().double_value(&[]);
        common::measured(
            &format!("parity_optim/{kind:?} group b"),
            diff,
            f64::NAN,
            1e-6,
        );
        assert!(
            diff < 1e-6,
            "{kind:?} group {group:?}: max |diff| of b {diff}"
        );
        // the group really moved differently from the base parameter's settings
        assert!(!b.detach().allclose(&b0, 1e-3, 1e-3, false));
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn adam_matches_torch() {
    check(OptimKind::Adam, 0.0, None);
    check(OptimKind::Adam, 0.05, None);
    check(OptimKind::Adam, 0.05, Some((0.1, 0.0)));
}

#[test]
fn adamw_matches_torch() {
    check(OptimKind::Adamw, 0.01, None);
    check(OptimKind::Adamw, 0.01, Some((2.0, 0.2)));
}
