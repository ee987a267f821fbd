"""The homogenize step: averaged coefficients of the lower vessel hierarchies (paper, section Homogenization).

compartments.py  split of the forest at r_thresh into resolved and homogenized parts, the outlets
averaging.py     exact clipped segment sums and point sums over averaging volumes (numba, grid-binned)
sources.py       outlet flows spread by normalised Gaussians over the cells that can carry them
coefficients.py  the Coefficients contract of homogenized.nc, its checks and the beta floor
compute.py       homogenize(mesh, forest, ...) -> Coefficients
step.py          the front door: files in, homogenized.nc out
"""
