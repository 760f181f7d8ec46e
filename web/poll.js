// One fetch loop per view: a step that awaits its requests before the next is scheduled,
// so requests of one view never pile up however slow the daemon answers.
//
//   const loop = new Loop(async (signal, arg) => { ...; return 500; });   // ms to the next step
//   loop.start(arg)   // (re)start for arg: aborts the step in flight (its AbortSignal fires)
//   loop.kick()       // step now, or right after the step in flight (kicks coalesce)
//   loop.stop()       // abort and park
//   new Loop(name, step, { minGapMs: 200 })   // kicks closer than 200 ms coalesce
//
// step(signal, arg) returns the delay in ms before the next step, or null to wait for a
// kick.  A step that throws is reported on the console (a view's step catches the failures
// it shows in its region) and the loop waits for a kick.

function delay(ms, signal) {
  return new Promise((resolve) => {
    const done = () => {
      clearTimeout(timer);
      signal.removeEventListener("abort", done);
      resolve();
    };
    const timer = setTimeout(done, ms);
    signal.addEventListener("abort", done);
  });
}

export class Loop {
  constructor(name, step, { minGapMs = 0 } = {}) {
    this.name = name;
    this.step = step;
    this.minGapMs = minGapMs;
    this.ctrl = null; // the AbortController of the running loop
    this.arg = undefined;
    this.kicked = false; // a kick arrived while a step was in flight
    this.wake = null; // resolves the current sleep
  }

  get running() {
    return this.ctrl !== null;
  }

  start(arg) {
    this.stop();
    this.arg = arg;
    const ctrl = new AbortController();
    this.ctrl = ctrl;
    this.run(ctrl, arg);
  }

  // start for arg unless already running for an equal one (compared element-wise)
  follow(arg) {
    const same = (a, b) =>
      a === b || (Array.isArray(a) && Array.isArray(b) && a.length === b.length && a.every((v, i) => v === b[i]));
    if (arg === null || arg === undefined) this.stop();
    else if (!this.running || !same(arg, this.arg)) this.start(arg);
  }

  stop() {
    if (!this.ctrl) return;
    this.ctrl.abort();
    this.ctrl = null;
    this.arg = undefined;
    this.wakeUp();
  }

  kick() {
    if (!this.ctrl) return;
    this.kicked = true;
    this.wakeUp();
  }

  wakeUp() {
    const w = this.wake;
    this.wake = null;
    if (w) w();
  }

  sleep(ms, signal) {
    return new Promise((resolve) => {
      let timer = null;
      const done = () => {
        clearTimeout(timer);
        signal.removeEventListener("abort", done);
        if (this.wake === done) this.wake = null;
        resolve();
      };
      this.wake = done;
      signal.addEventListener("abort", done);
      if (ms !== null) timer = setTimeout(done, ms);
    });
  }

  async run(ctrl, arg) {
    const { signal } = ctrl;
    this.kicked = false;
    while (!signal.aborted) {
      this.kicked = false;
      let next = null;
      try {
        next = await this.step(signal, arg);
      } catch (e) {
        if (!signal.aborted) console.error(`the ${this.name} loop:`, e);
        next = null;
      }
      if (signal.aborted) return;
      const ended = performance.now();
      if (!this.kicked) await this.sleep(next ?? null, signal);
      const gap = this.minGapMs - (performance.now() - ended);
      if (gap > 0 && !signal.aborted) await delay(gap, signal); // kicks meanwhile coalesce
    }
  }
}
