# Column medians of the melanin fitted to these renders (pip install OpenEXR numpy). Without the
# highlight (the figures of docs/fit.md were made with --set ppm.roughness=0.001; ppm.highlight=false
# leaves it out exactly):
#   for c in step hi lo; do derma render $c.toml --set ppm.roughness=0.001 --exr $c.exr
#     derma fit-image $c.exr --out $c-maps.exr --scene base.toml --photons 10000; done
#   python3 prof.py
import OpenEXR, numpy as np
def ch(path, name):
    with OpenEXR.File(path) as f:
        parts = f.parts[0].channels
        return np.array(parts[name].pixels, dtype=float)
out = {}
for c in ['step', 'hi', 'lo']:
    m = ch(c + '-maps.exr', 'melanin'); fitted = ch(c + '-maps.exr', 'fitted')
    m = np.where(fitted > 0, m, np.nan)
    out[c] = m
    print(c, m.shape, 'median', np.nanmedian(m), 'mean', np.nanmean(m))
w = out['step'].shape[1]
# columns: image x → patch x over 3.6 mm, centred
px = 3.6 / w
cols = np.nanmedian(out['step'], axis=0)
# bin by 4 columns
for k in range(0, w, 4):
    x = -1.8 + (k + 2) * px
    print(f"x {x:+.3f} mm  melanin median {np.nanmedian(out['step'][:, k:k+4]):.4f}")
print('hi plateau', np.nanmedian(out['hi']), 'lo plateau', np.nanmedian(out['lo']))
