# The seed's figures as one job: the room through a keratoconic eye, an eye
# before and after LASIK, and an aberration-free eye, at a 5.7 mm pupil (the
# keratoconus coefficients were measured over 5 mm, so it renders at 5 mm).
# The room is seen through the seed's 46 degree field (the built-in default is 60).
# An explicit task list: each task names a scene and an eye from the lists.
name: seed-figures
scenes:
  - builtin: room
    width: 960
    fov_deg: 46
eyes:
  - builtin: keratoconus
  - {name: pre-lasik, builtin: myope-3d}
  - builtin: post-lasik
  - name: aberration-free
    zernike: {}
    pupil_mm: 6.0
render:
  quality: default
output:
  name: "{scene}_{optics}_{pupil}"
  extras: [psf_sheet]
tasks:
  - {scene: room, eye: keratoconus}
  - {scene: room, eye: pre-lasik, pupil_mm: 5.7}
  - {scene: room, eye: post-lasik, pupil_mm: 5.7}
  - {scene: room, eye: aberration-free, pupil_mm: 5.7}
