//! The settings PM and PPM share: how the eye pass places sample points, the highlight's lobe,
//! and how photons' wavelengths are drawn and stored; one validation for both.
use super::volume::GatherVolume;
use crate::photon::WavelengthSampling;

/// What `[pm]` and `[ppm]` share (each section spells these keys itself).
#[derive(Clone, Debug, PartialEq)]
pub struct EyeSettings {
    /// Spacing Δx of the eye sample points [mm].
    pub step_mm: f64,
    /// Transmittance below which an eye ray stops placing points.
    pub cutoff: f64,
    /// GGX roughness of the surface's specular lobe (a rough surface, `render.surface_roughness`
    /// > 0, uses its own α for the lobe too).
    pub roughness: f64,
    /// Whether the surface's first reflection (the highlight) reaches the film; `false` is a
    /// camera behind crossed polarisers, which sees only the light that entered the skin (what
    /// `derma fit-image` models).
    pub highlight: bool,
    /// Eye rays per pixel (jittered when > 1), each placing its own sample points.
    pub spp: u32,
    /// How photon wavelengths are drawn.
    pub wavelength_sampling: WavelengthSampling,
    /// Wavelength bins each photon path carries (hero wavelengths, 1..=4; 1 is the original
    /// one bin per photon).
    pub hero_wavelengths: usize,
    /// Probability of storing a photon at each scattering event (1 = every event, as the
    /// original; lower values keep memory for more, less correlated photon paths).
    pub store_probability: f64,
    /// The gather's volume: the sphere inside the true layer, or the two-plane closed form.
    pub gather_volume: GatherVolume,
}

impl Default for EyeSettings {
    fn default() -> Self {
        EyeSettings {
            step_mm: 0.01,
            cutoff: 1e-3,
            roughness: 0.3,
            highlight: true,
            spp: 1,
            wavelength_sampling: WavelengthSampling::Importance,
            hero_wavelengths: crate::transport::MAX_HEROES,
            store_probability: 1.0,
            gather_volume: GatherVolume::Relief,
        }
    }
}

impl EyeSettings {
    /// Checks ranges (`section` names the scene section in errors).
    pub fn validate(&self, section: &str) -> crate::Result<()> {
        let bad = |m: String| Err(crate::Error::Invalid(m));
        let (step_mm, cutoff, roughness) = (self.step_mm, self.cutoff, self.roughness);
        let (store, heroes, spp) = (self.store_probability, self.hero_wavelengths, self.spp);
        if !(step_mm.is_finite() && (1e-4..=1.0).contains(&step_mm)) {
            return bad(format!(
                "{section}.step_mm = {step_mm} must be in [1e-4, 1]"
            ));
        }
        if !(cutoff > 0.0 && cutoff < 1.0) {
            return bad(format!("{section}.cutoff = {cutoff} must be in (0, 1)"));
        }
        if !(1e-3..=1.0).contains(&roughness) {
            return bad(format!(
                "{section}.roughness = {roughness} must be in [1e-3, 1]"
            ));
        }
        if !(store > 0.0 && store <= 1.0) {
            return bad(format!(
                "{section}.store_probability = {store} must be in (0, 1]"
            ));
        }
        let max = crate::transport::MAX_HEROES;
        if heroes == 0 || heroes > max {
            return bad(format!(
                "{section}.hero_wavelengths = {heroes} must be in 1..={max}"
            ));
        }
        if spp == 0 || spp > 256 {
            return bad(format!("{section}.spp = {spp} must be in 1..=256"));
        }
        Ok(())
    }
}
