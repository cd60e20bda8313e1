/*
 * LD_PRELOAD shim for Debian's user-mode-linux 6.1 on hosts with a large XSAVE state (AMX).
 *
 * UML restores a guest process's FPU state with PTRACE_SETREGSET(NT_X86_XSTATE) using a buffer
 * sized for its own idea of the xstate. Recent host kernels reject (EFAULT) any NT_X86_XSTATE
 * buffer smaller than the host's full xstate size, and UML panics at its first user process with
 * "ptrace set fp regs failed, errno = 14".
 *
 * Fix: for that one request, read the full state with PTRACE_GETREGSET into a host-sized buffer,
 * copy UML's bytes over its prefix, and write the full buffer back. Every other request goes
 * straight to the real ptrace(2) system call.
 *
 * Build: gcc -O2 -shared -fPIC -o ptrace_shim.so ptrace_shim.c
 */
#define _GNU_SOURCE
#include <errno.h>
#include <stdarg.h>
#include <string.h>
#include <sys/ptrace.h>
#include <sys/syscall.h>
#include <sys/types.h>
#include <sys/uio.h>
#include <unistd.h>

#ifndef NT_X86_XSTATE
#define NT_X86_XSTATE 0x202
#endif

/* Comfortably above any x86 xstate size seen so far (AMX hosts: about 11 KiB). */
#define HOST_XSTATE_MAX (64 * 1024)

static unsigned char host_xstate[HOST_XSTATE_MAX] __attribute__((aligned(64)));

static long raw_ptrace(long request, pid_t pid, void *addr, void *data)
{
    return syscall(SYS_ptrace, request, pid, addr, data);
}

long ptrace(enum __ptrace_request request, ...)
{
    va_list ap;
    va_start(ap, request);
    pid_t pid = va_arg(ap, pid_t);
    void *addr = va_arg(ap, void *);
    void *data = va_arg(ap, void *);
    va_end(ap);

    long req = (long)request;

    /* glibc's PEEK* convention: the word comes back as the return value, not through data. */
    if (req == PTRACE_PEEKTEXT || req == PTRACE_PEEKDATA || req == PTRACE_PEEKUSER) {
        long word;
        errno = 0;
        long ret = raw_ptrace(req, pid, addr, &word);
        if (ret < 0)
            return -1;
        errno = 0;
        return word;
    }

    if (req == PTRACE_SETREGSET && (long)addr == NT_X86_XSTATE && data != NULL) {
        struct iovec *iov = data;
        struct iovec full = { host_xstate, sizeof(host_xstate) };
        if (raw_ptrace(PTRACE_GETREGSET, pid, (void *)(long)NT_X86_XSTATE, &full) == 0
            && iov->iov_len < full.iov_len) {
            memcpy(host_xstate, iov->iov_base, iov->iov_len);
            long ret = raw_ptrace(PTRACE_SETREGSET, pid, (void *)(long)NT_X86_XSTATE, &full);
            return ret;
        }
        /* Fall through: UML's buffer is already full size, or GETREGSET failed. */
    }

    return raw_ptrace(req, pid, addr, data);
}
