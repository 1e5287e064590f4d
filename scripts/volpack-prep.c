/*
 * volpack-prep: VolPack's whole preprocessing of the example scene, timed in parts, so that
 * shearwarp's preprocessing (gradients, normals, classification and RLE from the raw
 * samples) can be set beside the same work in VolPack: vpVolumeNormals (gradients and
 * normals into the voxel fields) and vpClassifyVolume (classification and the run-length
 * encoded volumes). The set-up is that of ../shared/bench/volpack/vpbench.c, whose prep_ms
 * times vpClassifyVolume only.
 *
 * usage: volpack-prep FILE NX NY NZ      (raw uint8, x fastest, no header)
 * build: gcc -O2 -o volpack-prep volpack-prep.c -lvolpack -lm
 */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include <volpack.h>

typedef struct { short normal; unsigned char density; unsigned char gradient; } Voxel;

static double now_ms(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1e3 + t.tv_nsec / 1e6;
}

static void check(vpContext *vpc, vpResult r, const char *what) {
    if (r != VP_OK) {
        fprintf(stderr, "volpack-prep: %s: %s\n", what, vpGetErrorString(vpGetError(vpc)));
        exit(1);
    }
}

int main(int argc, char **argv) {
    if (argc != 5) {
        fprintf(stderr, "usage: volpack-prep FILE NX NY NZ\n");
        return 2;
    }
    int nx = atoi(argv[2]), ny = atoi(argv[3]), nz = atoi(argv[4]);
    if (nx <= 0 || ny <= 0 || nz <= 0) {
        fprintf(stderr, "volpack-prep: dimensions must be positive\n");
        return 2;
    }
    size_t n = (size_t)nx * ny * nz;
    unsigned char *density = malloc(n);
    FILE *f = fopen(argv[1], "rb");
    if (!density || !f || fread(density, 1, n, f) != n) {
        fprintf(stderr, "volpack-prep: cannot read %zu voxels from %s\n", n, argv[1]);
        return 1;
    }
    fclose(f);

    vpContext *vpc = vpCreateContext();
    Voxel *dummy = NULL;
    check(vpc, vpSetVolumeSize(vpc, nx, ny, nz), "volume size");
    check(vpc, vpSetVoxelSize(vpc, sizeof(Voxel), 3, 2, 2), "voxel size");
    check(vpc, vpSetVoxelField(vpc, 0, sizeof(short), vpFieldOffset(dummy, normal), VP_NORM_MAX), "normal field");
    check(vpc, vpSetVoxelField(vpc, 1, 1, vpFieldOffset(dummy, density), 255), "density field");
    check(vpc, vpSetVoxelField(vpc, 2, 1, vpFieldOffset(dummy, gradient), VP_GRAD_MAX), "gradient field");
    Voxel *vox = malloc(n * sizeof(Voxel));
    if (!vox) {
        fprintf(stderr, "volpack-prep: out of memory\n");
        return 1;
    }
    check(vpc, vpSetRawVoxels(vpc, vox, n * sizeof(Voxel), sizeof(Voxel), nx * sizeof(Voxel),
                              (size_t)nx * ny * sizeof(Voxel)), "raw voxels");
    static float density_ramp[256], gradient_ramp[VP_GRAD_MAX + 1];
    int dx[] = {0, 24, 255};
    float dy[] = {0.0f, 1.0f, 1.0f};
    int gx[] = {0, 5, 20, 221};
    float gy[] = {0.0f, 0.0f, 1.0f, 1.0f};
    vpRamp(density_ramp, sizeof(float), 3, dx, dy);
    vpRamp(gradient_ramp, sizeof(float), 4, gx, gy);
    check(vpc, vpSetClassifierTable(vpc, 0, 1, density_ramp, sizeof(density_ramp)), "density table");
    check(vpc, vpSetClassifierTable(vpc, 1, 2, gradient_ramp, sizeof(gradient_ramp)), "gradient table");
    check(vpc, vpSetd(vpc, VP_MIN_VOXEL_OPACITY, 0.05), "min opacity");

    double t0 = now_ms();
    check(vpc, vpVolumeNormals(vpc, density, n, 1, 2, 0), "normals");
    double t1 = now_ms();
    check(vpc, vpClassifyVolume(vpc), "classify");
    double t2 = now_ms();
    printf("volpack prep: volume %dx%dx%d normals_ms %.3f classify_ms %.3f total_ms %.3f\n",
           nx, ny, nz, t1 - t0, t2 - t1, t2 - t0);
    return 0;
}
