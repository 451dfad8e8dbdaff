/* A flat interface to the vendored ImageStreamIO for src/io/shm.rs: plain types in and
 * out, so the Rust side needs no mirror of the IMAGE structures. Errors the library reports
 * are kept (per thread) for the caller to read, not printed. */
#include <errno.h>
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "ImageStreamIO.h"

static __thread char last_error[512];

static errno_t keep_error(const char *file, const char *func, int line, errno_t code,
                          char *message) {
    (void)file;
    (void)line;
    snprintf(last_error, sizeof last_error, "%s: %s (code %d)", func, message ? message : "",
             (int)code);
    return IMAGESTREAMIO_SUCCESS;
}

const char *cmws_isio_last_error(void) { return last_error; }

/* Called once, before any other call (Rust's Once orders it before every other thread's
 * calls): besides quieting the library, it makes the library settle its stream directory.
 * ImageStreamIO_filename fills a static directory name on its first call without a lock;
 * two threads making their first calls at once could read it half-written, find no such
 * directory and fall back to /tmp for the rest of the process. */
void cmws_isio_quiet(void) {
    char settle[4096];
    ImageStreamIO_set_printError(keep_error);
    ImageStreamIO_filename(settle, sizeof settle, "cmws");
}

typedef struct {
    char version[32];
    char name[80];
    uint8_t naxis;
    uint32_t size[3];
    uint8_t datatype;
    uint8_t shared;
    uint8_t write;
    uint16_t sem;
    uint16_t nbkw;
    uint64_t nelement;
    uint64_t cnt0;
    uint64_t cnt1;
    int64_t writetime_sec, writetime_nsec;
    int64_t atime_sec, atime_nsec;
    int32_t creator_pid;
    uint32_t cb_size;
} cmws_isio_info;

typedef struct {
    char name[16];
    char type; /* 'L', 'D' or 'S'; 'N' unused */
    int64_t numl;
    double numf;
    char valstr[16];
    char comment[80];
} cmws_isio_keyword;

IMAGE *cmws_isio_new(void) { return calloc(1, sizeof(IMAGE)); }

void cmws_isio_free(IMAGE *image) { free(image); }

/* `history`: frames kept in the circular buffer (0: none). */
int cmws_isio_create(IMAGE *image, const char *name, uint32_t nx, uint32_t ny,
                     uint8_t datatype, int nsem, int nkw, uint32_t history) {
    uint32_t size[3] = {nx, ny, 1};
    last_error[0] = 0;
    return ImageStreamIO_createIm_gpu(image, name, ny > 1 ? 2 : 1, size, datatype, -1, 1, nsem,
                                      nkw, MATH_DATA, history);
}

int cmws_isio_open(IMAGE *image, const char *name) {
    last_error[0] = 0;
    return ImageStreamIO_openIm(image, name);
}

int cmws_isio_close(IMAGE *image) { return ImageStreamIO_closeIm(image); }

int cmws_isio_destroy(IMAGE *image) { return ImageStreamIO_destroyIm(image); }

void cmws_isio_info_of(const IMAGE *image, cmws_isio_info *out) {
    const IMAGE_METADATA *md = image->md;
    memset(out, 0, sizeof *out);
    memcpy(out->version, md->version, sizeof out->version);
    out->version[sizeof out->version - 1] = 0;
    memcpy(out->name, md->name, sizeof out->name);
    out->name[sizeof out->name - 1] = 0;
    out->naxis = md->naxis;
    memcpy(out->size, md->size, sizeof out->size);
    out->datatype = md->datatype;
    out->shared = md->shared;
    out->write = md->write;
    out->sem = md->sem;
    out->nbkw = md->NBkw;
    out->nelement = md->nelement;
    out->cnt0 = md->cnt0;
    out->cnt1 = md->cnt1;
    out->writetime_sec = md->writetime.tv_sec;
    out->writetime_nsec = md->writetime.tv_nsec;
    out->atime_sec = md->atime.tv_sec;
    out->atime_nsec = md->atime.tv_nsec;
    out->creator_pid = md->creatorPID;
    out->cb_size = md->CBsize;
}

/* Bytes of the data array. */
uint64_t cmws_isio_bytes(const IMAGE *image) {
    return image->md->nelement * (uint64_t)ImageStreamIO_typesize(image->md->datatype);
}

/* The stream's clock (the one writetime is stamped with), nanoseconds. */
int64_t cmws_isio_now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_ISIO, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

static int64_t ns_of(struct timespec t) { return (int64_t)t.tv_sec * 1000000000 + t.tv_nsec; }

/* The writer protocol, as ImageStreamIO_UpdateIm_atime keeps it: write = 1, copy, keywords,
 * the copy into the circular buffer's next slot, writetime and atime, cnt0++, write = 0,
 * every semaphore posted. One addition: the slot's CBFRAMEMD (which the layout reserves and
 * the library leaves unset) gets the frame's cnt0, cnt1, atime and writetime, its cnt0 set to
 * UINT64_MAX while the slot is overwritten, so a reader can take a frame it fell behind on
 * from the buffer and know it whole. `atime_ns` < 0 stamps atime with writetime. */
int cmws_isio_write(IMAGE *image, const void *data, uint64_t bytes,
                    const cmws_isio_keyword *kws, int nkw, int64_t atime_ns) {
    if (bytes != cmws_isio_bytes(image)) return -1;
    if (nkw > image->md->NBkw) return -2;
    volatile IMAGE_METADATA *md = image->md;
    md->write = 1;
    __sync_synchronize();
    memcpy(image->array.raw, data, bytes);
    for (int k = 0; k < nkw; k++) {
        IMAGE_KEYWORD *kw = &image->kw[k];
        memcpy(kw->name, kws[k].name, sizeof kw->name);
        kw->type = kws[k].type;
        if (kws[k].type == 'L') kw->value.numl = kws[k].numl;
        else if (kws[k].type == 'D') kw->value.numf = kws[k].numf;
        else memcpy(kw->value.valstr, kws[k].valstr, sizeof kw->value.valstr);
        memcpy(kw->comment, kws[k].comment, sizeof kw->comment);
        kw->cnt++;
    }
    struct timespec now;
    clock_gettime(CLOCK_ISIO, &now);
    struct timespec at = now;
    if (atime_ns >= 0) {
        at.tv_sec = atime_ns / 1000000000;
        at.tv_nsec = atime_ns % 1000000000;
    }
    if (md->CBsize > 0) {
        uint32_t slot = md->CBindex + 1 >= md->CBsize ? 0 : md->CBindex + 1;
        volatile CBFRAMEMD *cb = &image->CircBuff_md[slot];
        cb->cnt0 = UINT64_MAX;
        __sync_synchronize();
        memcpy((uint8_t *)image->CBimdata + md->imdatamemsize * slot, data, bytes);
        cb->cnt1 = md->cnt1;
        cb->atime = at;
        cb->writetime = now;
        __sync_synchronize();
        cb->cnt0 = md->cnt0 + 1;
        md->CBcycle += slot == 0;
        md->CBindex = slot;
    }
    md->writetime = now;
    md->atime = at;
    __sync_synchronize();
    md->cnt0++;
    __sync_synchronize();
    md->write = 0;
    ImageStreamIO_sempost(image, -1);
    return 0;
}

/* The counter of the last frame written. */
uint64_t cmws_isio_cnt0(const IMAGE *image) { return ((volatile IMAGE_METADATA *)image->md)->cnt0; }

/* Copies frame `cnt0` out of the circular buffer: 0 copied (with its times), 1 not there
 * (no buffer, not yet written, overwritten, or being overwritten), -1 wrong size.
 * A slot whose CBFRAMEMD names the frame (cmws's writer) gives its times. A writer that
 * leaves CBFRAMEMD unset (ImageStreamIO_UpdateIm: the reference library) still writes frame
 * c into slot c mod CBsize (CBindex starts at 0 and each post moves it one on before cnt0++):
 * the frame is taken from there while the writer is at least two posts from overwriting it,
 * its times unknown (-1). */
int cmws_isio_read_kept(IMAGE *image, uint64_t cnt0, void *dst, uint64_t bytes,
                        int64_t *writetime_ns, int64_t *atime_ns) {
    if (bytes != cmws_isio_bytes(image)) return -1;
    volatile IMAGE_METADATA *md = image->md;
    uint32_t n = md->CBsize;
    if (n == 0 || cnt0 == 0) return 1;
    for (uint32_t slot = 0; slot < n; slot++) {
        volatile CBFRAMEMD *cb = &image->CircBuff_md[slot];
        if (cb->cnt0 != cnt0) continue;
        __sync_synchronize();
        int64_t wt = ns_of(cb->writetime);
        int64_t at = ns_of(cb->atime);
        memcpy(dst, (uint8_t *)image->CBimdata + md->imdatamemsize * slot, bytes);
        __sync_synchronize();
        if (cb->cnt0 != cnt0) return 1;
        *writetime_ns = wt;
        *atime_ns = at;
        return 0;
    }
    /* by position: the writer copies frame cnt0 + n into this slot while its counter is at
     * cnt0 + n - 1, so the copy is whole if the counter stays below that throughout */
    uint64_t now = md->cnt0;
    __sync_synchronize();
    uint32_t index = md->CBindex;
    if (cnt0 > now || now + 1 >= cnt0 + n) return 1;
    /* the writer's buffer is in step with its counter (or one post on, mid-update) */
    if (index != now % n && index != (now + 1) % n) return 1;
    uint32_t slot = (uint32_t)(cnt0 % n);
    memcpy(dst, (uint8_t *)image->CBimdata + md->imdatamemsize * slot, bytes);
    __sync_synchronize();
    if (md->cnt0 + 1 >= cnt0 + n) return 1;
    *writetime_ns = -1;
    *atime_ns = -1;
    return 0;
}

/* Sets `write` to 1 and leaves it there, as a writer that dies mid-write does (for tests). */
void cmws_isio_mark_writing(IMAGE *image) { image->md->write = 1; }

/* A semaphore for this reader: the first one no other live reader holds. */
int cmws_isio_semindex(IMAGE *image) { return ImageStreamIO_getsemwaitindex(image, 0); }

/* Waits on semaphore `index` for at most `timeout_ns`: 0 posted, 1 timed out, 2 interrupted
 * by a signal, -1 error. */
int cmws_isio_wait(IMAGE *image, int index, int64_t timeout_ns) {
    if (index < 0 || index >= image->md->sem) return -1;
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts); /* sem_timedwait's clock */
    int64_t ns = ts.tv_nsec + timeout_ns % 1000000000;
    ts.tv_sec += timeout_ns / 1000000000 + ns / 1000000000;
    ts.tv_nsec = ns % 1000000000;
    if (sem_timedwait(image->semptr[index], &ts) == 0) return 0;
    return errno == ETIMEDOUT ? 1 : errno == EINTR ? 2 : -1;
}

/* Drains semaphore `index` (frames posted before the reader started). */
void cmws_isio_flush(IMAGE *image, int index) {
    if (index >= 0 && index < image->md->sem) ImageStreamIO_semflush(image, index);
}

/* Copies the data out if no write is under way and none began during the copy: 0 copied,
 * 1 a write is under way (or began), -1 wrong size. `cnt0` and the write time of the copy. */
int cmws_isio_read(IMAGE *image, void *dst, uint64_t bytes, uint64_t *cnt0,
                   int64_t *writetime_ns, int64_t *atime_ns) {
    if (bytes != cmws_isio_bytes(image)) return -1;
    volatile IMAGE_METADATA *md = image->md;
    uint64_t before = md->cnt0;
    __sync_synchronize();
    if (md->write) return 1;
    int64_t wt = ns_of(md->writetime);
    int64_t at = ns_of(md->atime);
    memcpy(dst, image->array.raw, bytes);
    __sync_synchronize();
    if (md->write || md->cnt0 != before) return 1;
    *cnt0 = before;
    *writetime_ns = wt;
    *atime_ns = at;
    return 0;
}

int cmws_isio_keyword_at(const IMAGE *image, int k, cmws_isio_keyword *out) {
    if (k < 0 || k >= image->md->NBkw) return -1;
    const IMAGE_KEYWORD *kw = &image->kw[k];
    memset(out, 0, sizeof *out);
    memcpy(out->name, kw->name, sizeof out->name);
    out->name[sizeof out->name - 1] = 0;
    out->type = kw->type;
    if (kw->type == 'L') out->numl = kw->value.numl;
    else if (kw->type == 'D') out->numf = kw->value.numf;
    else if (kw->type == 'S') {
        memcpy(out->valstr, kw->value.valstr, sizeof out->valstr);
        out->valstr[sizeof out->valstr - 1] = 0;
    }
    memcpy(out->comment, kw->comment, sizeof out->comment);
    out->comment[sizeof out->comment - 1] = 0;
    return 0;
}

/* The file a stream of this name lives in ($MILK_SHM_DIR/<name>.im.shm). */
int cmws_isio_filename(const char *name, char *out, size_t len) {
    return ImageStreamIO_filename(out, len, name);
}

/* The layout of stream file `path` as this build reads it: the file's size, the size this
 * build's structures give a stream of its metadata (0 where the metadata cannot be sized),
 * its imdatamemsize and nelement x the element size. 0 read, -1 the file cannot be read. */
int cmws_isio_layout(const char *path, uint64_t *file_size, uint64_t *expected_size,
                     uint64_t *imdatamemsize, uint64_t *data_bytes) {
    *file_size = *expected_size = *imdatamemsize = *data_bytes = 0;
    int fd = open(path, O_RDONLY);
    if (fd < 0) return -1;
    struct stat st;
    if (fstat(fd, &st) != 0) {
        close(fd);
        return -1;
    }
    *file_size = (uint64_t)st.st_size;
    if ((size_t)st.st_size < sizeof(IMAGE_METADATA)) {
        close(fd);
        return 0;
    }
    uint8_t *map = mmap(0, st.st_size, PROT_READ, MAP_PRIVATE, fd, 0);
    close(fd);
    if (map == MAP_FAILED) return -1;
    IMAGE probe;
    memset(&probe, 0, sizeof probe);
    probe.md = (IMAGE_METADATA *)map;
    *imdatamemsize = probe.md->imdatamemsize;
    int size = ImageStreamIO_typesize(probe.md->datatype);
    if (size > 0) *data_bytes = probe.md->nelement * (uint64_t)size;
    /* sizing reads the metadata and writes only into `probe` */
    if (ImageStreamIO_image_sizing(&probe, map) == IMAGESTREAMIO_SUCCESS)
        *expected_size = probe.memsize;
    munmap(map, st.st_size);
    return 0;
}
