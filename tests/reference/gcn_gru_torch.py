#!/usr/bin/env python3
"""Loads a `hoi export` of a GCN-GRU run into real PyTorch Geometric / PyTorch
modules (GCNConv, torch.nn.GRU via load_state_dict, Linear) and compares their
probabilities with `hoi infer --format jsonl` output. Needs torch and
torch_geometric (see scripts/bench/pyg_ecc.py); the CI test uses the plain-Python
gcn_gru_reference.py instead.

usage: gcn_gru_torch.py EXPORT_DIR DATA.csv PREDICTIONS.jsonl
"""
import csv, json, os, sys

import torch
from torch_geometric.nn import GCNConv

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ecc_reference import read_safetensors
export, data, predictions = sys.argv[1:4]
card=json.load(open(os.path.join(export, 'model_card.json'))); a=card['architecture']
t={k: torch.tensor(v[1]).reshape(v[0]) for k,v in read_safetensors(os.path.join(export, 'model.safetensors')).items()}
emb=torch.nn.Embedding.from_pretrained(t['emb.weight'])
convs=[]
for l,w in enumerate(a['gcn_widths']):
    c=GCNConv(t[f'convs.{l}.lin.weight'].shape[1], w); c.lin.weight.data=t[f'convs.{l}.lin.weight']; c.bias.data=t[f'convs.{l}.bias']; convs.append(c)
gru=torch.nn.GRU(a['step_input_width'], a['gru_hidden'], batch_first=True)
gru.load_state_dict({k[4:]:v for k,v in t.items() if k.startswith('gru.')})
fc=torch.nn.Linear(*t['fc1.weight'].shape[::-1]); fc.weight.data=t['fc1.weight']; fc.bias.data=t['fc1.bias']
vocab={o:i for i,o in enumerate(card['objects'])}
views={}
for r in csv.DictReader(open(data)):
    k=(r['sample'],int(r['frame']),r['robot']); n,p=views.setdefault(k,([],None))
    node=(r['object'],[float(r['x']),float(r['y']),float(r['z'])])
    if r['object']==card['input']['anchor']:
        n.insert(0,node); p=[float(r[f'pose_{i}']) for i in range(a['pose_dim'])] if r['pose_0'] else None; views[k]=(n,p)
    else: n.append(node)
def embed(nodes):
    x=torch.cat([emb(torch.tensor([vocab[o] for o,_ in nodes])), torch.tensor([p for _,p in nodes])],1)
    ei=[[0,j] for j in range(1,len(nodes))]+[[j,0] for j in range(1,len(nodes))]
    c=torch.tensor(nodes[0][1]); w=[float(torch.dist(torch.tensor(p),c)) for _,p in nodes[1:]]*2
    ei=torch.tensor(ei,dtype=torch.long).t().reshape(2,-1); ew=torch.tensor(w)
    h=x
    for conv in convs: h=torch.relu(conv(h,ei,ew))
    return h[0]
worst=0
for line in open(predictions):
    p=json.loads(line); own=p['robot']; robots=a['robots']
    assert a['fusion']=='concat' and a['robot_slots']=='fixed', 'this check implements concat fusion with fixed robot slots'
    steps=[]
    for s in range(a['steps']):
        f=p['frame']-(a['steps']-1-s)*a['stride_frames']
        def view(rb): return views.get((p['sample'],f,rb)) if f>=0 else None
        E=a['gcn_widths'][-1]; v=view(own)
        x=[embed(v[0]) if v else torch.zeros(E), torch.tensor([1.0 if v else 0.0])]
        if a['pose_dim']>0:
            pose=v[1] if v else None
            x+=[torch.tensor(pose) if pose else torch.zeros(a['pose_dim']), torch.tensor([1.0 if pose else 0.0])]
        if len(robots)>1:
            # Robot r in slot r whoever looks (the own robot's slot zeros), then who looks.
            for rb in robots:
                v=view(rb) if rb!=own else None
                x+=[embed(v[0]) if v else torch.zeros(E), torch.tensor([1.0 if v else 0.0])]
            x.append(torch.tensor([1.0 if rb==own else 0.0 for rb in robots]))
        steps.append(torch.cat(x))
    out,_=gru(torch.stack(steps).unsqueeze(0)); probs=torch.softmax(fc(out[0,-1])/card['temperature'],0)
    ours=[p['probabilities'][l] for l in card['labels']]
    worst=max(worst,max(abs(a_-b_) for a_,b_ in zip(ours,probs.tolist())))
print('max abs diff vs torch GCNConv + nn.GRU:', worst)
# A release check fails, not only reports: 1e-5 is far above f32 rounding of
# probabilities and far below any real difference.
sys.exit(0 if worst <= 1e-5 else 1)
