# Training pairs for a deblurring or refraction-estimation model: `vrtorch dataset`
# (not `vrtorch run`), docs/training_data.md. Each of the 256 samples crops one of
# the photos (with its depth map: 16-bit proximity, 1e-4 D per count) at a random
# place and renders it through its own eye from the Thibos 2002 population, with
# a random spectacle error and pupil. Point `glob` and `depth` at your own photos;
# leave `depth` out to place each crop on a plane (`depth: plane` or `tilted`).
name: training-pairs
images:
  glob: "photos/*.png"
  depth: "photos/depth/{stem}.png"
  depth_kind: diopters
  depth_scale_m: 0.0001
  pixel_arcmin: 2.0
eyes:
  pupil_mm: [3.0, 6.0]
  sphere: [-2.0, 0.5]
  cylinder: [-1.0, 0.0]
  accommodation: [0.0, 0.5]
count: 256
seed: 0
crop: 48
render:
  quality: draft
output:
  format: png8
  extras: [depth, psf, coefficients]
  webdataset: {samples_per_shard: 64}
