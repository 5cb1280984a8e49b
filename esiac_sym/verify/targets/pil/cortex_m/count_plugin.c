/* QEMU TCG plugin (API v1, QEMU 7.2): exact per-call instruction counts of one
 * guest function.  A call starts when the instruction at entry= is executed
 * right after a call-site instruction (site=ADDR:SIZE); it ends when the
 * instruction at call-site+size is reached at the same nesting depth. */
#include <stdint.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
typedef uint64_t qemu_plugin_id_t;
struct qemu_plugin_tb; struct qemu_plugin_insn;
enum qemu_plugin_cb_flags { QEMU_PLUGIN_CB_NO_REGS, QEMU_PLUGIN_CB_R_REGS, QEMU_PLUGIN_CB_RW_REGS };
typedef struct { const char *target_name; struct { int min, cur; } version;
                 bool system_emulation; union { struct { int smp_vcpus, max_vcpus; } system; }; } qemu_info_t;
typedef void (*tb_trans_cb)(qemu_plugin_id_t, struct qemu_plugin_tb *);
typedef void (*udata_cb)(unsigned int, void *);
typedef void (*exit_cb)(qemu_plugin_id_t, void *);
void qemu_plugin_register_vcpu_tb_trans_cb(qemu_plugin_id_t, tb_trans_cb);
void qemu_plugin_register_vcpu_insn_exec_cb(struct qemu_plugin_insn *, udata_cb, enum qemu_plugin_cb_flags, void *);
void qemu_plugin_register_atexit_cb(qemu_plugin_id_t, exit_cb, void *);
size_t qemu_plugin_tb_n_insns(const struct qemu_plugin_tb *);
struct qemu_plugin_insn *qemu_plugin_tb_get_insn(const struct qemu_plugin_tb *, size_t);
uint64_t qemu_plugin_insn_vaddr(const struct qemu_plugin_insn *);
size_t qemu_plugin_insn_size(const struct qemu_plugin_insn *);
__attribute__((visibility("default"))) int qemu_plugin_version = 1;

#define MAXS 4096
static uint64_t entry, sites[MAXS], rets[64], cnt[64], prev_pc, prev_sz, total;
static unsigned nsites, depth, ncalls;
static FILE *out;

static bool is_site(uint64_t pc) {
    for (unsigned i = 0; i < nsites; i++) if ((sites[i] >> 8) == pc) return true;
    return false;
}
static void on_insn(unsigned int vcpu, void *ud) {
    uint64_t pc = (uint64_t)(uintptr_t)ud >> 8, sz = (uintptr_t)ud & 0xff;
    (void)vcpu; total++;
    if (depth && pc == rets[depth - 1]) {          /* returned */
        depth--;
        if (depth == 0) { fprintf(out, "%llu\n", (unsigned long long)cnt[0]); ncalls++; }
        else cnt[depth - 1] += cnt[depth];
    }
    if (pc == entry && is_site(prev_pc) && depth < 64) {
        rets[depth] = prev_pc + prev_sz;
        cnt[depth++] = 0;
    }
    if (depth) cnt[depth - 1]++;
    prev_pc = pc; prev_sz = sz;
}
static void on_tb(qemu_plugin_id_t id, struct qemu_plugin_tb *tb) {
    (void)id;
    for (size_t i = 0, n = qemu_plugin_tb_n_insns(tb); i < n; i++) {
        struct qemu_plugin_insn *insn = qemu_plugin_tb_get_insn(tb, i);
        uintptr_t ud = (uintptr_t)(qemu_plugin_insn_vaddr(insn) << 8 | qemu_plugin_insn_size(insn));
        qemu_plugin_register_vcpu_insn_exec_cb(insn, on_insn, QEMU_PLUGIN_CB_NO_REGS, (void *)ud);
    }
}
static void plugin_exit(qemu_plugin_id_t id, void *p) {
    (void)id; (void)p;
    fprintf(out, "total %llu calls %u open %u\n", (unsigned long long)total, ncalls, depth);
    fclose(out);
}
__attribute__((visibility("default")))
int qemu_plugin_install(qemu_plugin_id_t id, const qemu_info_t *info, int argc, char **argv) {
    (void)info;
    for (int i = 0; i < argc; i++) {
        if (!strncmp(argv[i], "entry=", 6)) entry = strtoull(argv[i] + 6, NULL, 0);
        else if (!strncmp(argv[i], "out=", 4)) out = fopen(argv[i] + 4, "w");
        else if (!strncmp(argv[i], "sites=", 6)) {
            FILE *f = fopen(argv[i] + 6, "r");
            unsigned long long a;
            while (f && nsites < MAXS && fscanf(f, "%llx", &a) == 1) sites[nsites++] = a << 8;
            if (f) fclose(f);
        }
    }
    if (!out || !entry || !nsites) return -1;
    qemu_plugin_register_vcpu_tb_trans_cb(id, on_tb);
    qemu_plugin_register_atexit_cb(id, plugin_exit, NULL);
    return 0;
}
