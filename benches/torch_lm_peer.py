"""PyTorch + transformers peer for `corplex bench lm`.

Times the same work corplex times, on the same shapes, and prints one JSON
object. Run in a venv with torch and transformers (see README, Benchmarks).

  train:    AdamW steps of GPT2LMHeadModel on random ids [batch, seq]
  generate: greedy `generate` with the KV cache from a prompt of --prompt ids
"""
import argparse
import json
import time

import torch
from transformers import GPT2Config, GPT2LMHeadModel

p = argparse.ArgumentParser()
p.add_argument("--mode", choices=["train", "generate"], required=True)
p.add_argument("--vocab", type=int, required=True)
p.add_argument("--n-embd", type=int, required=True)
p.add_argument("--n-layer", type=int, required=True)
p.add_argument("--n-head", type=int, required=True)
p.add_argument("--n-positions", type=int, required=True)
p.add_argument("--batch", type=int, default=8)
p.add_argument("--seq", type=int, default=128)
p.add_argument("--steps", type=int, default=5)
p.add_argument("--prompt", type=int, default=48)
p.add_argument("--new-tokens", type=int, default=64)
p.add_argument("--threads", type=int, default=0)
a = p.parse_args()
if a.threads:
    torch.set_num_threads(a.threads)
torch.manual_seed(0)
cfg = GPT2Config(vocab_size=a.vocab, n_positions=a.n_positions, n_embd=a.n_embd,
                 n_layer=a.n_layer, n_head=a.n_head, resid_pdrop=0.0,
                 embd_pdrop=0.0, attn_pdrop=0.0)
model = GPT2LMHeadModel(cfg)
out = {"threads": torch.get_num_threads(), "torch": torch.__version__}
if a.mode == "train":
    model.train()
    opt = torch.optim.AdamW(model.parameters(), lr=5e-4, eps=1e-8, weight_decay=0.0)
    ids = torch.randint(0, a.vocab, (a.batch, a.seq))

    def step():
        opt.zero_grad()
        loss = model(input_ids=ids, labels=ids).loss
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
    step()  # two warm-up steps, as corplex takes
    step()
    t = time.perf_counter()
    for _ in range(a.steps):
        step()
    dt = time.perf_counter() - t
    out.update(tokens_per_sec=a.batch * a.seq * a.steps / dt, seconds=dt, steps=a.steps)
else:
    model.eval()
    ids = torch.randint(0, a.vocab, (1, a.prompt))
    with torch.no_grad():
        model.generate(ids, max_new_tokens=4, do_sample=False, min_new_tokens=4)
        t = time.perf_counter()
        model.generate(ids, max_new_tokens=1, do_sample=False, min_new_tokens=1)
        ttft = time.perf_counter() - t
        t = time.perf_counter()
        model.generate(ids, max_new_tokens=a.new_tokens, do_sample=False,
                       min_new_tokens=a.new_tokens)
        dt = time.perf_counter() - t
    out.update(ttft_ms=ttft * 1000, tokens_per_sec=a.new_tokens / dt, seconds=dt)
print(json.dumps(out))
