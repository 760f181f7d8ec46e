/*
 * A fake PicoQuant PHLib (PicoHarp 300, PHLib 3.0 API) for the driver tests.
 *
 * It produces a deterministic T2 stream: photon i (0 <= i < NPHOT) at tick
 * i*100000 + (i*7919 % 1000), channel 0 when i % 3 == 0 else 1, encoded with overflow
 * records at every multiple of the PicoHarp T2 wraparound 210698240 and one marker
 * (bits 0x2, dropped when PH_SetMarkerEnable disables M2) just before photon 100.
 * PH_ReadFiFo hands out at most 1000 records per
 * call.  Test hooks (not PHLib): FAKE_SetScenario(0 normal, 1 FIFO overrun after 2500
 * records are read: 500 records dropped and FLAG_FIFOFULL raised, 2 USB bulk-read failure
 * after 2500 records), FAKE_GetLog (calls made, ';'-separated).
 *
 * Built with -DOLD_API it exports the PHLib 2.x CFD setters (PH_SetCFDLevel,
 * PH_SetCFDZeroCross) instead of PH_SetInputCFD and reports version "2.3".
 */
#include <stdio.h>
#include <string.h>

#define NPHOT 5000
#define WRAP 210698240LL
#define MAXREC (NPHOT + 16)
#define FLAG_FIFOFULL 0x0003

static unsigned int recs[MAXREC];
static int nrec = 0, pos = 0, opened = 0, initialized = 0, running = 0, ctc = 0;
static int binning = 0, scenario = 0, flags = 0, dropped = 0, marker_enable = 0xF;
static char logbuf[4096];

static void logcall(const char *s) {
    if (strlen(logbuf) + strlen(s) + 2 < sizeof logbuf) {
        strcat(logbuf, s);
        strcat(logbuf, ";");
    }
}

static void generate(void) {
    long long wraps = 0;
    nrec = 0;
    for (int i = 0; i < NPHOT; i++) {
        long long t = (long long)i * 100000 + (i * 7919) % 1000;
        unsigned int ch = (i % 3 == 0) ? 0u : 1u;
        while (t >= (wraps + 1) * WRAP) {
            recs[nrec++] = 0xFu << 28;
            wraps++;
        }
        if (i == 100 && (marker_enable & 0x2))
            recs[nrec++] = (0xFu << 28) | ((unsigned int)(t - wraps * WRAP) & ~0xFu) | 0x2u;
        recs[nrec++] = (ch << 28) | (unsigned int)(t - wraps * WRAP);
    }
}

int PH_GetLibraryVersion(char *version) {
#ifdef OLD_API
    strcpy(version, "2.3");
#else
    strcpy(version, "3.0");
#endif
    return 0;
}

int PH_GetErrorString(char *errstring, int errcode) {
    switch (errcode) {
    case -1: strcpy(errstring, "ERROR_DEVICE_OPEN_FAIL"); break;
    case -19: strcpy(errstring, "ERROR_INVALID_OPTION"); break;
    case -22: strcpy(errstring, "ERROR_NOT_INITIALIZED"); break;
    case -37: strcpy(errstring, "ERROR_USB_BULKRD_FAIL"); break;
    default: sprintf(errstring, "ERROR_%d", errcode);
    }
    return 0;
}

int PH_OpenDevice(int devidx, char *serial) {
    if (devidx != 1) return -1; /* the only device sits at index 1 */
    strcpy(serial, "FAKE0001");
    opened = 1;
    logcall("OpenDevice 1");
    return 0;
}

int PH_CloseDevice(int devidx) {
    if (devidx == 1) opened = initialized = running = 0;
    logcall("CloseDevice");
    return 0;
}

int PH_Initialize(int devidx, int mode) {
    if (!opened || devidx != 1) return -1;
    if (mode != 2) return -19;
    initialized = 1;
    logcall("Initialize 2");
    return 0;
}

int PH_Calibrate(int devidx) { logcall("Calibrate"); return initialized ? 0 : -22; }

int PH_SetSyncDiv(int devidx, int div) {
    char s[64];
    if (!initialized) return -22;
    if (div < 1 || div > 8) return -19;
    sprintf(s, "SetSyncDiv %d", div);
    logcall(s);
    return 0;
}

#ifdef OLD_API
int PH_SetCFDLevel(int devidx, int channel, int value) {
    char s[64];
    if (!initialized) return -22;
    sprintf(s, "SetCFDLevel %d %d", channel, value);
    logcall(s);
    return 0;
}
int PH_SetCFDZeroCross(int devidx, int channel, int value) {
    char s[64];
    if (!initialized) return -22;
    sprintf(s, "SetCFDZeroCross %d %d", channel, value);
    logcall(s);
    return 0;
}
#else
int PH_SetInputCFD(int devidx, int channel, int level, int zc) {
    char s[64];
    if (!initialized) return -22;
    if (channel < 0 || channel > 1 || level < 0 || level > 800 || zc < 0 || zc > 20) return -19;
    sprintf(s, "SetInputCFD %d %d %d", channel, level, zc);
    logcall(s);
    return 0;
}
#endif

int PH_SetBinning(int devidx, int b) {
    char s[64];
    if (!initialized) return -22;
    if (b < 0 || b > 7) return -19;
    binning = b;
    sprintf(s, "SetBinning %d", b);
    logcall(s);
    return 0;
}

int PH_SetMarkerEdges(int devidx, int me0, int me1, int me2, int me3) {
    char s[64];
    if (!initialized) return -22;
    sprintf(s, "SetMarkerEdges %d %d %d %d", me0, me1, me2, me3);
    logcall(s);
    return 0;
}

#ifndef OLD_API
int PH_SetMarkerEnable(int devidx, int en0, int en1, int en2, int en3) {
    char s[64];
    if (!initialized) return -22;
    marker_enable = (en0 ? 1 : 0) | (en1 ? 2 : 0) | (en2 ? 4 : 0) | (en3 ? 8 : 0);
    sprintf(s, "SetMarkerEnable %d %d %d %d", en0, en1, en2, en3);
    logcall(s);
    return 0;
}
#endif

int PH_GetResolution(int devidx, double *resolution) {
    if (!initialized) return -22;
    *resolution = 4.0 * (1 << binning);
    return 0;
}

int PH_GetBaseResolution(int devidx, double *resolution, int *binsteps) {
    if (!initialized) return -22;
    *resolution = 4.0;
    *binsteps = 8;
    return 0;
}

int PH_StartMeas(int devidx, int tacq) {
    char s[64];
    if (!initialized) return -22;
    generate();
    pos = 0;
    flags = 0;
    dropped = 0;
    running = 1;
    ctc = 1; /* all data is already in the FIFO */
    sprintf(s, "StartMeas %d", tacq);
    logcall(s);
    return 0;
}

int PH_StopMeas(int devidx) { running = 0; logcall("StopMeas"); return 0; }

int PH_CTCStatus(int devidx, int *ctcstatus) {
    if (!initialized) return -22;
    *ctcstatus = ctc;
    return 0;
}

int PH_GetFlags(int devidx, int *f) {
    if (!initialized) return -22;
    *f = flags;
    return 0;
}

int PH_ReadFiFo(int devidx, unsigned int *buffer, int count, int *nactual) {
    int n;
    if (!initialized) return -22;
    if (scenario == 2 && pos >= 2500) return -37;
    if (scenario == 1 && pos >= 2500 && !dropped) {
        pos += 500; /* the FIFO overran: these records never reach the host */
        dropped = 1;
        flags = FLAG_FIFOFULL;
    }
    n = nrec - pos;
    if (n > 1000) n = 1000;
    if (n > count) n = count;
    if (scenario != 0 && pos < 2500 && pos + n > 2500) n = 2500 - pos;
    if (n < 0) n = 0;
    memcpy(buffer, recs + pos, (size_t)n * sizeof(unsigned int));
    pos += n;
    *nactual = n;
    return 0;
}

/* --- test hooks ----------------------------------------------------------------- */
void FAKE_SetScenario(int s) { scenario = s; }
int FAKE_GetLog(char *buf, int n) {
    strncpy(buf, logbuf, (size_t)n - 1);
    buf[n - 1] = 0;
    logbuf[0] = 0;
    return 0;
}
