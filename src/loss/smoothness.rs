//! Edge-aware disparity smoothness: nianticlabs/monodepth2 @ b676244 `layers.py`
//! (`get_smooth_loss`) and `trainer.py` (`compute_losses`: mean-normalised disparity, weight
//! `disparity_smoothness / 2^s`).
use anyhow::{ensure, Result};
use tch::Tensor;

/// Edge-aware smoothness of one disparity map against its image (Monodepth2 `get_smooth_loss`
/// on `disp / (mean_{H,W}(disp) + 1e-7)`):
///
/// `L = mean(|∂x d̂|·exp(−mean_c|∂x I|)) + mean(|∂y d̂|·exp(−mean_c|∂y I|))`,
/// `d̂ = d / (mean_{H,W} d + 1e-7)`, forward differences; the two means run over different sizes.
///
/// # Shapes
/// `disp`: `[B, 1, H, W]` (native scale), `img`: `[B, 3, H, W]` at the same scale → 0-d.
pub fn edge_aware_smoothness(disp: &Tensor, img: &Tensor) -> Result<Tensor> {
    Ok(smoothness_grouped(disp, img, 1)?.squeeze_dim(0))
}

/// [`edge_aware_smoothness`] of `groups` equal, group-major slices of the batch: `[groups]`.
pub fn smoothness_grouped(disp: &Tensor, img: &Tensor, groups: i64) -> Result<Tensor> {
    let (b, _, h, w) = disp.size4()?;
    let (bi, _, hi, wi) = img.size4()?;
    ensure!(
        (b, h, w) == (bi, hi, wi),
        "smoothness: disparity {:?} and image {:?} differ in batch or size",
        disp.size(),
        img.size()
    );
    let mean = disp.mean_dim([2i64, 3].as_slice(), true, None);
    let d = disp / (mean + 1e-7);
    let dx = (d.narrow(3, 0, w - 1) - d.narrow(3, 1, w - 1)).abs();
    let dy = (d.narrow(2, 0, h - 1) - d.narrow(2, 1, h - 1)).abs();
    let ix = (img.narrow(3, 0, w - 1) - img.narrow(3, 1, w - 1))
        .abs()
        .mean_dim(1, true, None);
    let iy = (img.narrow(2, 0, h - 1) - img.narrow(2, 1, h - 1))
        .abs()
        .mean_dim(1, true, None);
    ensure!(
        b % groups == 0,
        "smoothness: batch {b} is not {groups} equal groups"
    );
    let group_mean = |x: Tensor| x.reshape([groups, -1]).mean_dim(1, false, None);
    Ok(group_mean(dx * (-ix).exp()) + group_mean(dy * (-iy).exp()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn constant_disparity_is_smooth_and_scale_invariant() {
        let opts = (Kind::Float, Device::Cpu);
        let img = Tensor::rand([2, 3, 8, 10], opts);
        let flat = Tensor::ones([2, 1, 8, 10], opts) * 0.3;
        assert!(
            edge_aware_smoothness(&flat, &img)
                .unwrap()
                .double_value(&[])
                .abs()
                < 1e-7
        );
        let d = Tensor::rand([2, 1, 8, 10], opts) + 0.1;
        let a = edge_aware_smoothness(&d, &img).unwrap().double_value(&[]);
        let b = edge_aware_smoothness(&(&d * 7.0), &img)
            .unwrap()
            .double_value(&[]);
        assert!((a - b).abs() < 1e-5 * a.abs());
        assert!(edge_aware_smoothness(&d, &img.narrow(3, 0, 9)).is_err());
    }
}
