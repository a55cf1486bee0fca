# Intel Research Lab (Seattle), occupancy grid: derived by coopmcl (filters/mapping.py) from Intel Research Lab dataset, Dirk Hähnel, via Radish; SLAM-corrected copy from Schaefer et al., IROS 2018 (PLE) (github.com/acschaefer/ple, data/carmen/intel-corrected.log.gz). See SOURCE.md.
image: intel-lab.pgm
mode: trinary
resolution: 0.05
origin:
- -20.900000000000002
- -24.25
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
