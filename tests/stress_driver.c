/* Stress driver for the generated C: calls every function of a generated folder on inputs read from stdin.
 *
 * Built by tests/cdriver.py with the folder's sources and a table (stress_table.h) written from its
 * manifest.json; compiled with sanitizers (-fsanitize=address,undefined), under valgrind, or plain.
 *
 * Input (stdin, binary, native endianness): records of an int32 function index followed by that
 * function's inputs, concatenated, as real_t.
 *
 * Output (stdout, binary), per record: int32 status[5], then four copies of the outputs (real_t,
 * concatenated): 0 the CasADi convention with exact-size heap arrays (work arrays zeroed), 1 the same with
 * the work arrays filled with NaN, 2 the plain-array _eval wrapper, 3 every arg[i] NULL (reads as zeros).
 * status[4] is the call with every arg[i] and res[i] NULL. Outputs not written keep the sentinel, a
 * signaling NaN no arithmetic produces.
 *
 * With the argument --stack, instead: one line per function, "name bytes", the deepest stack any of its
 * records reached through the CasADi entry point, measured by painting the stack (libm included).
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "stress_table.h"

static void die(const char* what) {
    fprintf(stderr, "stress_driver: %s\n", what);
    exit(2);
}

static void* xmalloc(size_t n) {
    void* p = malloc(n);
    if (p == NULL && n != 0) die("out of memory");
    return p;
}

static real_t sentinel(void) {
    real_t v;
    if (sizeof(real_t) == 8) {
        uint64_t bits = UINT64_C(0x7ff00000deadbeef);
        memcpy(&v, &bits, sizeof v);
    } else {
        uint32_t bits = UINT32_C(0x7f80beef);
        memcpy(&v, &bits, sizeof v);
    }
    return v;
}

typedef struct {
    const stress_fn* f;
    int_t sz_arg, sz_res, sz_iw, sz_w;
} sizes_t;

static sizes_t sizes_of(const stress_fn* f) {
    sizes_t s;
    s.f = f;
    s.sz_arg = s.sz_res = s.sz_iw = s.sz_w = -1;
    if (f->work(&s.sz_arg, &s.sz_res, &s.sz_iw, &s.sz_w) != 0) die("_work returned non-zero");
    if (s.sz_arg < f->n_in || s.sz_res < f->n_out || s.sz_iw < 0 || s.sz_w < 0) die("_work sizes too small");
    if (f->n_in_fn() != f->n_in || f->n_out_fn() != f->n_out) die("_n_in/_n_out disagree with the manifest");
    return s;
}

/* One call through the CasADi convention; every array on the heap at its exact size (ASan redzones). */
static int call_raw(const sizes_t* s, real_t* const* in, real_t* out_flat, int null_args, int null_res,
                    int nan_work) {
    const stress_fn* f = s->f;
    const real_t** arg = (const real_t**)xmalloc((size_t)s->sz_arg * sizeof *arg);
    real_t** res = (real_t**)xmalloc((size_t)s->sz_res * sizeof *res);
    int_t* iw = (int_t*)xmalloc((size_t)s->sz_iw * sizeof *iw);
    real_t* w = (real_t*)xmalloc((size_t)s->sz_w * sizeof *w);
    real_t* ins[STRESS_MAX_ARGS];
    real_t* outs[STRESS_MAX_ARGS];
    int i, j, status, off = 0;
    for (i = 0; i < s->sz_iw; ++i) iw[i] = nan_work ? (int_t)0x5a5a5a5a : 0;
    for (i = 0; i < s->sz_w; ++i) w[i] = nan_work ? (real_t)NAN : 0;
    for (i = 0; i < s->sz_arg; ++i) arg[i] = NULL;
    for (i = 0; i < s->sz_res; ++i) res[i] = NULL;
    for (i = 0; i < f->n_in; ++i) {
        ins[i] = (real_t*)xmalloc((size_t)f->in_size[i] * sizeof(real_t));
        memcpy(ins[i], in[i], (size_t)f->in_size[i] * sizeof(real_t));
        arg[i] = null_args ? NULL : ins[i];
    }
    for (j = 0; j < f->n_out; ++j) {
        outs[j] = (real_t*)xmalloc((size_t)f->out_size[j] * sizeof(real_t));
        for (i = 0; i < f->out_size[j]; ++i) outs[j][i] = sentinel();
        res[j] = null_res ? NULL : outs[j];
    }
    status = f->fn(arg, res, iw, w, 0);
    for (j = 0; j < f->n_out; ++j) {
        if (out_flat) memcpy(out_flat + off, outs[j], (size_t)f->out_size[j] * sizeof(real_t));
        off += f->out_size[j];
        free(outs[j]);
    }
    for (i = 0; i < f->n_in; ++i) free(ins[i]);
    free(arg);
    free(res);
    free(iw);
    free(w);
    return status;
}

static int call_eval(const stress_fn* f, real_t* const* in, real_t* out_flat) {
    real_t* ins[STRESS_MAX_ARGS];
    real_t* outs[STRESS_MAX_ARGS];
    int i, j, status, off = 0;
    for (i = 0; i < f->n_in; ++i) {
        ins[i] = (real_t*)xmalloc((size_t)f->in_size[i] * sizeof(real_t));
        memcpy(ins[i], in[i], (size_t)f->in_size[i] * sizeof(real_t));
    }
    for (j = 0; j < f->n_out; ++j) {
        outs[j] = (real_t*)xmalloc((size_t)f->out_size[j] * sizeof(real_t));
        for (i = 0; i < f->out_size[j]; ++i) outs[j][i] = sentinel();
    }
    status = f->eval(ins, outs);
    for (j = 0; j < f->n_out; ++j) {
        memcpy(out_flat + off, outs[j], (size_t)f->out_size[j] * sizeof(real_t));
        off += f->out_size[j];
        free(outs[j]);
    }
    for (i = 0; i < f->n_in; ++i) free(ins[i]);
    return status;
}

/* ---- stack painting: the probe's frame starts where the measured call's frame starts (same caller) */
#define PAINT_BYTES 32768
#define PAINT 0xA5

/* scanning reads what the measured call left in the painted bytes: deliberately "uninitialized" */
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
__attribute__((noinline)) static uintptr_t stack_probe(int scan) {
    volatile unsigned char buf[PAINT_BYTES];
    /* the frame begins above the saved frame pointer and the return address */
    uintptr_t start = (uintptr_t)__builtin_frame_address(0) + 2 * sizeof(void*);
    size_t i;
    if (!scan) {
        for (i = 0; i < PAINT_BYTES; ++i) buf[i] = PAINT;
        return 0;
    }
    for (i = 0; i < PAINT_BYTES; ++i)
        if (buf[i] != PAINT) break;
    return start - (uintptr_t)&buf[i];
}

__attribute__((noinline)) static uintptr_t measured_call(const stress_fn* f, const real_t** arg, real_t** res,
                                                         int_t* iw, real_t* w) {
    stack_probe(0);
    (void)f->fn(arg, res, iw, w, 0);
    return stack_probe(1);
}

static int read_record(int32_t* idx, real_t* values, int max_values) {
    const stress_fn* f;
    int i, total = 0;
    if (fread(idx, sizeof *idx, 1, stdin) != 1) return 0;
    if (*idx < 0 || *idx >= STRESS_N_FUNCS) die("bad function index");
    f = &STRESS_FUNCS[*idx];
    for (i = 0; i < f->n_in; ++i) total += f->in_size[i];
    if (total > max_values) die("record too long");
    if (fread(values, sizeof(real_t), (size_t)total, stdin) != (size_t)total) die("truncated record");
    return 1;
}

int main(int argc, char** argv) {
    static real_t values[4096], outbuf[4 * 4096];
    size_t deepest[STRESS_N_FUNCS];
    int stack_mode = argc > 1 && strcmp(argv[1], "--stack") == 0;
    int32_t idx;
    int k;
    for (k = 0; k < STRESS_N_FUNCS; ++k) deepest[k] = 0;
    while (read_record(&idx, values, 4096)) {
        const stress_fn* f = &STRESS_FUNCS[idx];
        sizes_t s = sizes_of(f);
        real_t* in[STRESS_MAX_ARGS];
        int32_t status[5];
        int i, off = 0, n_out = 0;
        for (i = 0; i < f->n_in; ++i) {
            in[i] = values + off;
            off += f->in_size[i];
        }
        for (i = 0; i < f->n_out; ++i) n_out += f->out_size[i];
        if (stack_mode) {
            const real_t* arg[64];
            real_t* res[64];
            int_t iw[256];
            real_t w[4096];
            uintptr_t used;
            if (s.sz_arg > 64 || s.sz_res > 64 || s.sz_iw > 256 || s.sz_w > 4096) die("work too large");
            for (i = 0; i < f->n_in; ++i) arg[i] = in[i];
            for (i = 0; i < f->n_out; ++i) res[i] = outbuf + 4096 * i;
            used = measured_call(f, arg, res, iw, w);
            if (used > deepest[idx]) deepest[idx] = used;
            continue;
        }
        status[0] = call_raw(&s, in, outbuf, 0, 0, 0);
        status[1] = call_raw(&s, in, outbuf + n_out, 0, 0, 1);
        status[2] = call_eval(f, in, outbuf + 2 * n_out);
        status[3] = call_raw(&s, in, outbuf + 3 * n_out, 1, 0, 0);
        status[4] = call_raw(&s, in, NULL, 0, 1, 0);
        if (fwrite(status, sizeof *status, 5, stdout) != 5 ||
            fwrite(outbuf, sizeof(real_t), (size_t)(4 * n_out), stdout) != (size_t)(4 * n_out))
            die("write failed");
    }
    if (stack_mode)
        for (k = 0; k < STRESS_N_FUNCS; ++k) printf("%s %lu\n", STRESS_FUNCS[k].name, (unsigned long)deepest[k]);
    return 0;
}
