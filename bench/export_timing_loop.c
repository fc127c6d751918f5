/* Timing loop for bench/bench_export.py: calls an exported <prefix>_act on a file of states, many times.
 *
 *   cc -std=c99 -O2 -I DIR -DCONTROLLER_HEADER='"name.h"' -DCONTROLLER_ACT=name_act -DN_INPUTS=4 \
 *      export_timing_loop.c DIR/name.c -o loop
 *   ./loop STATES.bin N_STATES PASSES MODE        (MODE 0: cycle through all states, 1: repeat the first)
 *
 * The controller is a separate translation unit, so every call is a real call, as in an embedding.
 * Prints ns per call and the checksum of the actions (so the calls cannot be optimised away).
 */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include CONTROLLER_HEADER

static double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

int main(int argc, char **argv)
{
    FILE *fh;
    double *states, sum = 0.0, t0, t1;
    long n, passes, mode, p, i;
    if (argc != 5) {
        fprintf(stderr, "usage: %s STATES.bin N_STATES PASSES MODE\n", argv[0]);
        return 2;
    }
    n = atol(argv[2]);
    passes = atol(argv[3]);
    mode = atol(argv[4]);
    states = malloc((size_t)n * N_INPUTS * sizeof(double));
    fh = fopen(argv[1], "rb");
    if (states == NULL || fh == NULL || fread(states, sizeof(double), (size_t)(n * N_INPUTS), fh) != (size_t)(n * N_INPUTS)) {
        fprintf(stderr, "cannot read %ld states from %s\n", n, argv[1]);
        return 2;
    }
    fclose(fh);
    for (i = 0; i < n; i++) sum += CONTROLLER_ACT(states + (mode ? 0 : i) * N_INPUTS); /* warm up */
    t0 = now_ns();
    for (p = 0; p < passes; p++) {
        for (i = 0; i < n; i++) {
            sum += CONTROLLER_ACT(states + (mode ? 0 : i) * N_INPUTS);
        }
    }
    t1 = now_ns();
    printf("%.3f %.17g\n", (t1 - t0) / ((double)passes * (double)n), sum);
    free(states);
    return 0;
}
