/* Estimates the 9D pose of each masked object of one RGB-D frame through the C ABI and prints one
 * line per object: "object K ok R00 .. R22 TX TY TZ SX SY SZ INLIER" (%.17g, rotation row-major),
 * or "object K failed".
 *
 * Build (after `cargo build --release -p unipose9d-capi`):
 *   cc -std=c11 -Wall -Wextra -Werror -Iinclude capi/examples/estimate.c \
 *      -Ltarget/release -lunipose9d_c -Wl,-rpath,"$PWD/target/release" -o estimate_c
 * Run on the shipped sample:
 *   ./estimate_c weights/unipose9d.safetensors samples/synth/rgb.png samples/synth/depth.png 1.0 \
 *      samples/synth/intrinsics.json 0 samples/synth/mask_0.png samples/synth/mask_1.png
 *
 * Arguments: WEIGHTS RGB DEPTH DEPTH_SCALE_MM INTRINSICS_JSON SEED MASK... */
#include <stdio.h>
#include <stdlib.h>

#include "unipose9d.h"

static int fail(const char *what) {
    fprintf(stderr, "%s: %s\n", what, unipose9d_last_error());
    return 1;
}

int main(int argc, char **argv) {
    if (argc < 8) {
        fprintf(stderr, "usage: %s WEIGHTS RGB DEPTH DEPTH_SCALE_MM INTRINSICS SEED MASK...\n", argv[0]);
        return 2;
    }
    const char *weights = argv[1];
    double depth_scale = strtod(argv[4], NULL);
    uint64_t seed = strtoull(argv[6], NULL, 10);
    size_t n = (size_t)(argc - 7);

    /* Images: ask for the size, then read. A camera driver would hand its own buffers instead. */
    uint32_t w = 0, h = 0, mw = 0, mh = 0;
    int64_t len = unipose9d_read_rgb(argv[2], NULL, 0, &w, &h);
    if (len < 0) return fail(argv[2]);
    uint8_t *rgb = malloc((size_t)len);
    uint16_t *depth = malloc((size_t)w * h * sizeof(uint16_t));
    uint8_t **masks = calloc(n, sizeof(uint8_t *));
    unipose9d_pose *poses = calloc(n, sizeof(unipose9d_pose));
    if (!rgb || !depth || !masks || !poses) return 1;
    if (unipose9d_read_rgb(argv[2], rgb, (size_t)len, &w, &h) < 0) return fail(argv[2]);
    if (unipose9d_read_depth(argv[3], depth, (size_t)w * h, &mw, &mh) < 0) return fail(argv[3]);
    if (mw != w || mh != h) {
        fprintf(stderr, "depth is %ux%u, RGB %ux%u\n", mw, mh, w, h);
        return 1;
    }
    double k[4];
    if (unipose9d_read_intrinsics(argv[5], k) < 0) return fail(argv[5]);
    for (size_t i = 0; i < n; i++) {
        masks[i] = malloc((size_t)w * h);
        if (!masks[i]) return 1;
        if (unipose9d_read_mask(argv[7 + i], masks[i], (size_t)w * h, &mw, &mh) < 0) return fail(argv[7 + i]);
        if (mw != w || mh != h) {
            fprintf(stderr, "%s is %ux%u, RGB %ux%u\n", argv[7 + i], mw, mh, w, h);
            return 1;
        }
    }

    unipose9d_estimator *est = unipose9d_estimator_new(weights, NULL);
    if (!est) return fail(weights);
    int32_t done = unipose9d_estimate_rgbd(est, w, h, rgb, (size_t)w * 3, depth, (size_t)w * sizeof(uint16_t),
                                           depth_scale, k[0], k[1], k[2], k[3],
                                           (const uint8_t *const *)masks, n, seed, poses);
    if (done < 0) return fail("unipose9d_estimate_rgbd");
    for (size_t i = 0; i < n; i++) {
        const unipose9d_pose *p = &poses[i];
        if (!p->ok) {
            printf("object %zu failed\n", i);
            continue;
        }
        printf("object %zu ok", i);
        for (int j = 0; j < 9; j++) printf(" %.17g", p->rotation[j]);
        for (int j = 0; j < 3; j++) printf(" %.17g", p->translation[j]);
        for (int j = 0; j < 3; j++) printf(" %.17g", p->size[j]);
        printf(" %.17g\n", p->inlier_ratio);
    }
    if (done < (int32_t)n) fprintf(stderr, "%s\n", unipose9d_last_error());
    unipose9d_estimator_free(est);
    for (size_t i = 0; i < n; i++) free(masks[i]);
    free(masks);
    free(poses);
    free(depth);
    free(rgb);
    return done == (int32_t)n ? 0 : 1;
}
