# A Kubernetes Indexed Job over one dataset: pod i gets JOB_COMPLETION_INDEX=i; --shard auto takes it as the
# shard index and --shard-count as the count, which must equal `completions`. Each pod infers its shard of
# the pair list and evaluates its shard of KITTI 2015 onto the shared volume; afterwards pool the metrics:
#
#   kubectl apply -f docs/k8s-indexed-job.yaml
#   psmnet-cl eval-merge /data/eval/shard-*.json --json /data/eval/kitti2015.json
#
# --skip-existing: a retried pod leaves the disparities an earlier attempt wrote (written atomically; an
# empty or unreadable file is inferred again; it is not checked which weights or max disparity made it).
# eval-merge refuses to merge until every pod's JSON is there (or --allow-partial).
apiVersion: batch/v1
kind: Job
metadata:
  name: psmnet
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimit: 8
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: psmnet
          image: psmnet-cl:latest   # an image with psmnet-cl and an OpenCL driver installed
          workingDir: /data
          command: ["/bin/sh", "-c"]
          args:
            - >-
              mkdir -p disp eval &&
              psmnet-cl infer --weights pretrained_model_KITTI2015.tar --align-corners
              --list pairs.txt --out-dir disp --format png --shard auto --shard-count 8 --skip-existing &&
              psmnet-cl eval --dataset kitti2015 --root data_scene_flow --weights pretrained_model_KITTI2015.tar
              --align-corners --shard auto --shard-count 8 --json eval/shard-$JOB_COMPLETION_INDEX.json
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: psmnet-data
