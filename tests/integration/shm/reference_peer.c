/* The other side of tests/integration/shm_interop.rs, written against the reference
 * ImageStreamIO API alone (vendor/ImageStreamIO, built into this program by the test).
 *
 *   reference_peer write NAME FRAMES PERIOD_MS   uint16 32 x 16 frames, pixel k of frame i
 *                                                = (i * 7 + k) % 65536, keyword FRAME = i
 *   reference_peer write-kept NAME FRAMES PERIOD_MS KEPT
 *                                                the same, the last KEPT frames in the
 *                                                stream's circular buffer
 *   reference_peer read NAME                     waits for one post, prints the fields
 *   reference_peer hold NAME SECONDS             claims a reader's semaphore, prints
 *                                                "held INDEX", sleeps  */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>
#include "ImageStreamIO.h"

static int write_frames(const char *name, int frames, int period_ms, int kept) {
    IMAGE image;
    uint32_t size[2] = {32, 16};
    if (ImageStreamIO_createIm_gpu(&image, name, 2, size, _DATATYPE_UINT16, -1, 1, 4, 2,
                                   MATH_DATA, kept) != IMAGESTREAMIO_SUCCESS)
        return 2;
    for (int i = 0; i < frames; i++) {
        image.md->write = 1;
        for (uint64_t k = 0; k < image.md->nelement; k++)
            image.array.UI16[k] = (uint16_t)((i * 7 + k) % 65536);
        strcpy(image.kw[0].name, "FRAME");
        image.kw[0].type = 'L';
        image.kw[0].value.numl = i;
        strcpy(image.kw[0].comment, "frame index");
        ImageStreamIO_UpdateIm(&image);
        usleep(period_ms * 1000);
    }
    ImageStreamIO_closeIm(&image);
    return 0;
}

static int read_one(const char *name) {
    IMAGE image;
    if (ImageStreamIO_openIm(&image, name) != IMAGESTREAMIO_SUCCESS) return 2;
    int sem = ImageStreamIO_getsemwaitindex(&image, 0);
    ImageStreamIO_semflush(&image, sem);
    printf("ready\n");
    fflush(stdout);
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    ts.tv_sec += 10;
    if (ImageStreamIO_semtimedwait(&image, sem, &ts) != 0) return 3;
    IMAGE_METADATA *md = image.md;
    printf("version=%s\nname=%s\ndatatype=%d\nnaxis=%d\nsize=%u,%u\nnelement=%lu\n",
           md->version, md->name, md->datatype, md->naxis, md->size[0], md->size[1],
           (unsigned long)md->nelement);
    printf("cnt0=%lu\nwrite=%d\nNBkw=%d\nsem=%d\n", (unsigned long)md->cnt0, md->write,
           md->NBkw, md->sem);
    printf("writetime=%ld.%09ld\n", (long)md->writetime.tv_sec, (long)md->writetime.tv_nsec);
    for (int k = 0; k < md->NBkw; k++) {
        IMAGE_KEYWORD *kw = &image.kw[k];
        if (kw->type == 'L') printf("kw=%s:L:%ld\n", kw->name, (long)kw->value.numl);
        if (kw->type == 'D') printf("kw=%s:D:%.17g\n", kw->name, kw->value.numf);
        if (kw->type == 'S') printf("kw=%s:S:%s\n", kw->name, kw->value.valstr);
    }
    printf("data=");
    for (uint64_t k = 0; k < md->nelement; k++)
        printf("%s%.9g", k ? "," : "", image.array.F[k]);
    printf("\n");
    ImageStreamIO_closeIm(&image);
    return 0;
}

static int hold(const char *name, int seconds) {
    IMAGE image;
    if (ImageStreamIO_openIm(&image, name) != IMAGESTREAMIO_SUCCESS) return 2;
    printf("held %d\n", ImageStreamIO_getsemwaitindex(&image, 0));
    fflush(stdout);
    sleep(seconds);
    ImageStreamIO_closeIm(&image);
    return 0;
}

int main(int argc, char **argv) {
    if (argc == 5 && !strcmp(argv[1], "write"))
        return write_frames(argv[2], atoi(argv[3]), atoi(argv[4]), 0);
    if (argc == 6 && !strcmp(argv[1], "write-kept"))
        return write_frames(argv[2], atoi(argv[3]), atoi(argv[4]), atoi(argv[5]));
    if (argc == 3 && !strcmp(argv[1], "read")) return read_one(argv[2]);
    if (argc == 4 && !strcmp(argv[1], "hold")) return hold(argv[2], atoi(argv[3]));
    fprintf(stderr,
            "usage: reference_peer write NAME FRAMES PERIOD_MS | write-kept NAME FRAMES "
            "PERIOD_MS KEPT | read NAME | hold NAME SECONDS\n");
    return 1;
}
