image: ../outside.pgm
occupied_thresh: 0.65
free_thresh: 0.196
